// DirectConv3d's row kernel and weight gradient for AVX-512F (compiled with -mavx512f -mfma; see
// direct_conv3d_kernel_impl.h). Called only where the CPU has AVX-512F.
#define M3VS_DIRECT_CONV_AVX512
#include "m3vs/model/direct_conv3d_kernel_impl.h"
#include "m3vs/model/direct_conv3d_wgrad_impl.h"
#include "m3vs/model/interleave_row_impl.h"

namespace m3vs::model::direct_conv {

void RunRowsAvx512(const Problem& p, int64_t begin, int64_t end) { RunRows<false>(p, begin, end); }

void WeightGradAvx512(const WeightGradProblem& p, int64_t begin, int64_t end, double* dw) {
  WeightGrad(p, begin, end, dw);
}

void InterleaveRowAvx512(float* out, const float* a, const float* b, int64_t n, bool add) {
  InterleaveRow(out, a, b, n, add);
}

void DeinterleaveRowAvx512(float* a, float* b, const float* in, int64_t n) {
  DeinterleaveRow(a, b, in, n);
}

}  // namespace m3vs::model::direct_conv
