#!/usr/bin/python3
"""A Python re-creation of the released M3VSNet unsupervised loss (mvsnet_loss in the authors'
models/mvsnet.py, per released-code-notes section 5), for m3vs's release-equivalence test
(src/m3vs/loss/release_loss_test.cc).

What it reproduces: the loss sees the depth it is given (the release passes the initial depth;
its normal-refined depth never reaches the loss); colours at pixel (4u + 1, 4v + 1); inverse
warping with grid_sample(align_corners=True, zeros) and the (W - 1)/2 normalisation; masks
"sampled value > 0" per element (colour or feature); SmoothL1 colour term plus the L1 image-
gradient term on m[..., :-1]; SSIM on the 1 x N strip of masked values; edge-aware smoothness
with alpha 1; VGG layers 8/15/22 with weights 0.2/0.8/0.4, depth resampled by F.interpolate
(bilinear, align_corners=False) and layer 22 warped with the 1/4-grid K (the release's in-place
aliasing bug); total = 0.8 photo + 0.2 ssim + 0.0067 smooth + perceptual, source views summed.
The VGG activations are synthetic ReLU maps with exact zeros (not VGG16 itself: the feature
term takes them as inputs), and the source images contain exactly-black blocks, so that the
release's masks differ from m3vs's geometric ones.

It also re-creates the release's normal-depth refinement (compute_normal_by_depth and
compute_depth_by_normal as they run, aliasing included) on the same depth, for
src/m3vs/model/normal_depth_test.cc.

Writes OUT_DIR/release_loss.pt, a plain dict of tensors: inputs (imgs (B,V,3,H,W), intrinsics
(B,V,3,3) at image resolution, extrinsics (B,V,4,4), depth (B,H/4,W/4), feat8/feat15/feat22
(B,V,C,H/s,W/s)) and the expected terms (photo, ssim, smooth, feat8/15/22 (unweighted, summed
over sources), perceptual, total), normals_release (B,3,H/4,W/4), refined_release (B,H/4,W/4).
usage: /usr/bin/python3 tools/release_reference_loss.py OUT_DIR
"""
import math
import os
import sys

import torch
import torch.nn.functional as F


def warp_coords(depth, k_ref, e_ref, k_src, e_src):
    """Source pixel (x, y) of every reference pixel (integer coordinates, camera z = depth)."""
    b, h, w = depth.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=depth.dtype), torch.arange(w, dtype=depth.dtype),
                            indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(h * w, dtype=depth.dtype)])
    rays = torch.matmul(torch.inverse(k_ref), pix.unsqueeze(0).expand(b, 3, h * w))
    pts = rays * depth.view(b, 1, -1)
    pts_h = torch.cat([pts, torch.ones(b, 1, h * w, dtype=depth.dtype)], 1)
    src = torch.matmul(torch.matmul(e_src, torch.inverse(e_ref)), pts_h)[:, :3]
    uv = torch.matmul(k_src, src)
    return (uv[:, 0] / uv[:, 2]).view(b, h, w), (uv[:, 1] / uv[:, 2]).view(b, h, w)


def sample(src, x, y):
    b, _, h, w = src.shape
    hh, ww = x.shape[1], x.shape[2]
    grid = torch.stack([x / ((w - 1) / 2) - 1, y / ((h - 1) / 2) - 1], -1).view(b, hh, ww, 2)
    return F.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def dh(t):  # the release's gradient_x: along H
    return t[..., :-1, :] - t[..., 1:, :]


def dw(t):  # the release's gradient_y: along W
    return t[..., :, :-1] - t[..., :, 1:]


def strip_ssim(a, b):
    g = torch.tensor([math.exp(-(i - 5) ** 2 / (2 * 1.5 ** 2)) for i in range(11)], dtype=a.dtype)
    g = g / g.sum()
    win = torch.outer(g, g).view(1, 1, 11, 11)
    a = a.view(1, 1, 1, -1)
    b = b.view(1, 1, 1, -1)
    conv = lambda t: F.conv2d(t, win, padding=5)
    mu_a, mu_b = conv(a), conv(b)
    var_a = conv(a * a) - mu_a ** 2
    var_b = conv(b * b) - mu_b ** 2
    cov = conv(a * b) - mu_a * mu_b
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a ** 2 + mu_b ** 2 + c1) * (var_a + var_b + c2))
    return s.mean()


def release_loss(imgs, k_img, extr, depth, feats):
    v = imgs.shape[1]
    k4 = k_img.clone()
    k4[:, :, :2, :] /= 4
    ref = imgs[:, 0, :, 1::4, 1::4]
    h, w = depth.shape[1], depth.shape[2]
    # Smoothness: once, on the reference, alpha 1, depth in scene units.
    wx = torch.exp(-dh(ref).abs().mean(1))
    wy = torch.exp(-dw(ref).abs().mean(1))
    smooth = (dh(depth) * wx).abs().mean() + (dw(depth) * wy).abs().mean()
    wx2 = torch.exp(-dh(dh(ref)).abs().mean(1))
    wy2 = torch.exp(-dw(dw(ref)).abs().mean(1))
    smooth = smooth + (dh(dh(depth)) * wx2).abs().mean() + (dw(dw(depth)) * wy2).abs().mean()
    photo = ssim = 0.0
    per_layer = {8: 0.0, 15: 0.0, 22: 0.0}
    for i in range(1, v):
        x, y = warp_coords(depth, k4[:, 0], extr[:, 0], k4[:, i], extr[:, i])
        # Features. Layer 8: 2K and 2x depth; 15: the grid; 22: K (the aliasing bug), 1/2 depth.
        for layer, scale, kscale in ((8, 2.0, 2.0), (15, 1.0, 1.0), (22, 0.5, 1.0)):
            if layer == 15:
                fx, fy = x, y
            else:
                d = F.interpolate(depth.unsqueeze(1), scale_factor=scale, mode="bilinear",
                                  align_corners=False).squeeze(1)
                kr = k4[:, 0].clone()
                ks = k4[:, i].clone()
                kr[:, :2] *= kscale
                ks[:, :2] *= kscale
                fx, fy = warp_coords(d, kr, extr[:, 0], ks, extr[:, i])
            warped = sample(feats[layer][:, i], fx, fy)
            m = warped > 0
            per_layer[layer] = per_layer[layer] + F.smooth_l1_loss(feats[layer][:, 0][m], warped[m])
        src = imgs[:, i, :, 1::4, 1::4]
        warped = sample(src, x, y)
        m = warped > 0
        photo = photo + F.smooth_l1_loss(ref[m], warped[m])
        gh = (dh(ref) - dh(warped)).abs()
        gw = (dw(ref) - dw(warped)).abs()
        photo = photo + gh[m[..., :-1, :]].mean() + gw[m[..., :, :-1]].mean()
        ssim = ssim + (1 - strip_ssim(ref[m], warped[m]))
    perceptual = 0.2 * per_layer[8] + 0.8 * per_layer[15] + 0.4 * per_layer[22]
    total = 0.8 * photo + 0.2 * ssim + 0.0067 * smooth + perceptual
    return {"photo": photo, "ssim": ssim, "smooth": smooth, "feat8_loss": per_layer[8],
            "feat15_loss": per_layer[15], "feat22_loss": per_layer[22],
            "perceptual": perceptual, "total": total}


def release_normals(depth, k):
    """compute_normal_by_depth (nei = 1): 4 normalised cross products, border 0. -> (B,H,W,3)"""
    b, h, w = depth.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=depth.dtype), torch.arange(w, dtype=depth.dtype),
                            indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(h * w, dtype=depth.dtype)])
    p = (torch.matmul(torch.inverse(k), pix.unsqueeze(0)) * depth.view(b, 1, -1))
    p = p.view(b, 3, h, w).permute(0, 2, 3, 1)
    at = lambda r, c: p[:, r:h - 2 + r, c:w - 2 + c, :]
    ctr = at(1, 1)
    dx0, dx1 = ctr - at(1, 0), ctr - at(1, 2)
    dy0, dy1 = at(0, 1) - ctr, at(2, 1) - ctr
    dx0y0, dx0y1 = at(0, 0) - ctr, ctr - at(2, 0)
    dx1y0, dx1y1 = at(0, 2) - ctr, ctr - at(2, 2)
    nrm = lambda v: F.normalize(v, dim=-1)
    n = nrm(nrm(torch.cross(dx1, dy1, dim=-1)) + nrm(torch.cross(dx0, dy0, dim=-1)) +
            nrm(torch.cross(dx0y1, dx0y0, dim=-1)) + nrm(torch.cross(dx1y0, dx1y1, dim=-1)))
    return F.pad(n, (0, 0, 1, 1, 1, 1), "constant", 0)


def release_refine(depth, normal, k, image):
    """compute_depth_by_normal as it runs: 8 slice writes into ONE copy, then the weighted sum."""
    b, h, w = depth.shape
    aliased = depth.clone()
    d = depth[:, 1:-1, 1:-1]
    n = normal[:, 1:-1, 1:-1, :]
    ys, xs = torch.meshgrid(torch.arange(1, h - 1, dtype=depth.dtype),
                            torch.arange(1, w - 1, dtype=depth.dtype), indexing="ij")
    fx, fy = k[:, 0, 0].view(b, 1, 1), k[:, 1, 1].view(b, 1, 1)
    cx, cy = k[:, 0, 2].view(b, 1, 1), k[:, 1, 2].view(b, 1, 1)
    ray = lambda ox, oy: (xs + ox - cx) / fx * n[..., 0] + (ys + oy - cy) / fy * n[..., 1] + n[..., 2]
    den = lambda ox, oy: ray(ox, oy) + 1e-3 * (ray(ox, oy) == 0).float()
    num = ray(0, 0)
    y0 = den(0, -1)
    # (denominator, rows, cols) in the release's order; its x1 and y1 use the y0 denominator.
    writes = [(den(-1, 0), slice(1, -1), slice(0, -2)), (y0, slice(0, -2), slice(1, -1)),
              (y0, slice(1, -1), slice(2, None)), (y0, slice(2, None), slice(1, -1)),
              (den(-1, -1), slice(0, -2), slice(0, -2)), (den(1, -1), slice(0, -2), slice(2, None)),
              (den(-1, 1), slice(2, None), slice(0, -2)), (den(1, 1), slice(2, None), slice(2, None))]
    for dn, rows, cols in writes:
        aliased[:, rows, cols] = num / dn * d
    img = image.permute(0, 2, 3, 1)
    ctr = img[:, 1:-1, 1:-1, :]
    grads = [(img[:, 1:-1, :-2], (0, 0, 0, 2, 1, 1)), (img[:, :-2, 1:-1], (0, 0, 1, 1, 0, 2)),
             (img[:, 1:-1, 2:], (0, 0, 2, 0, 1, 1)), (img[:, 2:, 1:-1], (0, 0, 1, 1, 2, 0)),
             (img[:, :-2, :-2], (0, 0, 0, 2, 0, 2)), (img[:, :-2, 2:], (0, 0, 2, 0, 0, 2)),
             (img[:, 2:, :-2], (0, 0, 0, 2, 2, 0)), (img[:, 2:, 2:], (0, 0, 2, 0, 2, 0))]
    wts = torch.stack([torch.exp(-0.1 * F.pad(g - ctr, pad, "constant", 1e-3).abs().mean(3))
                       for g, pad in grads])
    wts = wts / wts.sum(0)
    return (torch.stack([aliased] * 8) * wts).sum(0)  # all 8 "maps" are the same tensor


def rotation_y(angle):
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=torch.float64)


def main():
    out_dir = sys.argv[1]
    os.makedirs(out_dir, exist_ok=True)
    torch.manual_seed(3)
    b, v, h, w = 2, 3, 64, 80
    imgs = torch.rand(b, v, 3, h, w) * 0.9 + 0.05
    imgs[:, 1:, :, 20:36, 24:44] = 0.0  # exactly black in the sources: masked out by the release
    imgs[:, 1:, 1, 40:52, 8:20] = 0.0   # one channel only: the mask is per element
    k = torch.tensor([[70.0, 0, 39.5], [0, 72.0, 31.5], [0, 0, 1]], dtype=torch.float64)
    extr = []
    for i in range(v):
        e = torch.eye(4, dtype=torch.float64)
        e[:3, :3] = rotation_y(0.03 * i)
        e[:3, 3] = torch.tensor([-30.0 * i, 4.0 * i, 2.0 * i], dtype=torch.float64)
        extr.append(e)
    extrinsics = torch.stack(extr).float().unsqueeze(0).repeat(b, 1, 1, 1)
    intrinsics = k.float().expand(b, v, 3, 3).contiguous()
    ys, xs = torch.meshgrid(torch.arange(h // 4).float(), torch.arange(w // 4).float(), indexing="ij")
    depth = (600 + 3 * xs + 2 * ys).unsqueeze(0).repeat(b, 1, 1) + 5 * torch.rand(b, h // 4, w // 4)
    feats = {s_layer: torch.relu(torch.randn(b, v, 4, h // st, w // st))
             for s_layer, st in ((8, 2), (15, 4), (22, 8))}
    with torch.no_grad():
        terms = release_loss(imgs, intrinsics, extrinsics, depth, feats)
    out = {"imgs": imgs, "intrinsics": intrinsics, "extrinsics": extrinsics, "depth": depth,
           "feat8": feats[8], "feat15": feats[15], "feat22": feats[22]}
    out.update({name: torch.as_tensor(t, dtype=torch.float64).reshape(()) for name, t in terms.items()})
    # The release's refinement of the same depth (what model.normal_depth_variant: release computes).
    k4 = intrinsics[:, 0].clone()
    k4[:, :2] /= 4
    normals = release_normals(depth, k4)
    out["normals_release"] = normals.permute(0, 3, 1, 2).contiguous()  # (B, 3, H, W)
    out["refined_release"] = release_refine(depth, normals, k4, imgs[:, 0, :, 1::4, 1::4])
    torch.save(out, os.path.join(out_dir, "release_loss.pt"))


if __name__ == "__main__":
    main()
