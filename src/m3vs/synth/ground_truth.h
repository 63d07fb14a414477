// Ground truth derived from the analytic scene: surface samples of the objects (the GT point
// cloud), their visibility in the cameras, colmap2mvsnet-style view-selection scores, and the
// DTU evaluation masks (ObsMask, Plane).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "m3vs/io/mat_file.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/synth/rig.h"
#include "m3vs/synth/scene.h"

namespace m3vs::synth {

struct SurfaceSample {
  Eigen::Vector3d point;   // on the analytic surface, mm
  Eigen::Vector3d normal;  // unit, outward
  int primitive = -1;      // index into Scene::primitives
};

// Samples every object surface (spheres, boxes, cylinders; not the ground or backdrop) on a
// near-uniform grid of the given spacing (mm): latitude rings on spheres, regular grids on box
// faces and cylinder sides, rings on caps. Deterministic order.
std::vector<SurfaceSample> SampleObjectSurfaces(const Scene& scene, double spacing);

// True when `sample` faces camera `camera`, projects inside its frame (an image of `size`) and
// the segment from the camera centre to the point hits nothing else.
bool IsVisible(const Scene& scene,
               const io::MvsCamera& camera,
               const cv::Size& size,
               const SurfaceSample& sample);

// Keeps the samples visible in at least one camera (order preserved); every camera's image is
// of `size`.
std::vector<SurfaceSample> KeepVisible(const Scene& scene,
                                       const std::vector<io::MvsCamera>& cameras,
                                       const cv::Size& size,
                                       const std::vector<SurfaceSample>& samples,
                                       int threads = 0);

// colmap2mvsnet's view-selection score for every pair, summed over the samples seen by both
// cameras: exp(-(theta - 5)^2 / (2 sigma^2)) with sigma 1 below 5 degrees and 10 above.
// Returns an N x N symmetric matrix with a zero diagonal. Every camera's image is of `size`.
Eigen::MatrixXd ViewSelectionScores(const Scene& scene,
                                    const std::vector<io::MvsCamera>& cameras,
                                    const cv::Size& size,
                                    const std::vector<SurfaceSample>& samples,
                                    int threads = 0);

// pair.txt content: for each view the `num_sources` best other views by score, descending (ties:
// lower id first).
io::PairFile MakePairFile(const Eigen::MatrixXd& scores, int num_sources = 10);

struct ObsMaskOptions {
  double resolution = 2.0;  // voxel size, mm (Res)
  double margin = 10.0;     // the bounding box extends this beyond the points, mm
  double dilation = 6.0;    // voxels within this (Chebyshev) distance of a point are set, mm
};

// The observed-voxel mask: voxels containing a point (index round((p - BB_min) / Res), as the
// DTU evaluation looks it up), dilated.
io::ObsMask MakeObsMask(const std::vector<Eigen::Vector3f>& points, const ObsMaskOptions& options);

// The ground plane as DTU's Plane.mat P: P' * [X; 1] > 0 above the table (z > ground z).
Eigen::Vector4d GroundPlane(const Scene& scene);

}  // namespace m3vs::synth
