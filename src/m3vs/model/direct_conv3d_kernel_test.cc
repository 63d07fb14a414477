// The direct 3-D convolution's SIMD bodies (direct_conv3d_kernel.h) on raw buffers, without
// LibTorch: every input and output is its own exact-size heap allocation, so that the sanitizer
// build (`make test-asan-core`, CI) sees any read or write past an end, and each result is
// compared with a scalar reference in double. direct_conv3d_test.cc checks the same kernels
// through their ATen entry points against at::conv3d.
#include "m3vs/model/direct_conv3d_kernel.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace m3vs::model::direct_conv {
namespace {

enum class Isa { kAvx512, kAvx2 };

std::string Name(Isa isa) { return isa == Isa::kAvx512 ? "avx512" : "avx2"; }

// The ISAs this CPU runs (the same check as direct_conv3d.cc's HostHas).
std::vector<Isa> HostIsas() {
  std::vector<Isa> isas;
  if (__builtin_cpu_supports("avx512f")) isas.push_back(Isa::kAvx512);
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) isas.push_back(Isa::kAvx2);
  return isas;
}

// n floats in an allocation of exactly that size (new float[0] for n = 0 is still unique).
std::unique_ptr<float[]> Buffer(int64_t n, std::mt19937& rng) {
  std::unique_ptr<float[]> b(new float[n]);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  for (int64_t i = 0; i < n; ++i) b[i] = u(rng);
  return b;
}

int Pick(std::mt19937& rng, int lo, int hi) {
  return std::uniform_int_distribution<int>(lo, hi)(rng);
}

// 1-3 taps and 0-2 zero padding per axis (Problem and WeightGradProblem alike).
template <typename P>
void PickTapsAndPadding(std::mt19937& rng, P& p) {
  p.kd = Pick(rng, 1, 3);
  p.kh = Pick(rng, 1, 3);
  p.kw = Pick(rng, 1, 3);
  p.pd = Pick(rng, 0, 2);
  p.ph = Pick(rng, 0, 2);
  p.pw = Pick(rng, 0, 2);
}

// A random forward problem: x with row strides past its width (so that reading past a row's end
// reads the next row's values, not zeros), outputs sometimes past the natural size.
struct Forward {
  Problem p;
  std::unique_ptr<float[]> x, weights, bias, y;
  std::vector<int64_t> oc0, offset;
  std::vector<int> size;
  std::vector<float> w;  // (Cout, Cin, kd, kh, kw) for the reference
  int64_t x_len = 0, y_len = 0;
  std::vector<float> y_before;  // pairs: dst as it was before the call
};

// pairs: a parity-pair problem (Problem::pairs), Cout even, kw = 2 with channel 2c's second W
// tap zero, y the exact-size dst (B, Cout / 2, 2 Dout, 2 Hout, 2 Wout) of random values.
std::unique_ptr<Forward> RandomForward(std::mt19937& rng,
                                       bool even_cin = false,
                                       bool pairs = false) {
  auto f = std::make_unique<Forward>();
  Problem& p = f->p;
  p.batch = Pick(rng, 1, 2);
  p.cin = even_cin ? 2 * Pick(rng, 1, 3) : Pick(rng, 1, 6);
  p.cout = pairs ? 2 * Pick(rng, 1, 10) : Pick(rng, 1, 19);
  if (!pairs && Pick(rng, 0, 3) == 0) p.cout = 1;  // prob's single channel (RowsK3) often
  p.din = Pick(rng, 1, 4);
  p.hin = Pick(rng, 1, 5);
  p.win = Pick(rng, 1, 120);
  PickTapsAndPadding(rng, p);
  if (pairs) {
    p.kw = 2, p.pw = 0;
  } else if (Pick(rng, 0, 1) == 1) {
    p.kw = 3, p.pw = 1;  // the three-tap path (TapsK3) half the time
  }
  p.dout = std::max<int64_t>(1, p.din + 2 * p.pd - p.kd + 1) + Pick(rng, 0, 1);
  p.hout = std::max<int64_t>(1, p.hin + 2 * p.ph - p.kh + 1) + Pick(rng, 0, 1);
  p.wout = std::max<int64_t>(1, p.win + 2 * p.pw - p.kw + 1) + Pick(rng, 0, 2);
  p.x_h = p.win + Pick(rng, 0, 3);
  p.x_d = p.hin * p.x_h;
  p.x_c = p.din * p.x_d;
  p.x_b = p.cin * p.x_c;
  f->x_len = p.batch * p.x_b;
  f->x = Buffer(f->x_len, rng);
  // Whole planes in one tile, or whole rows (the two layouts direct_conv3d.cc picks), or
  // smaller tiles; the prefetch as direct_conv3d.cc sets it, or none. A prefetch past a buffer
  // must never fault (nor be reported).
  if (Pick(rng, 0, 1) == 0) {
    p.tile_w = (p.wout + 95) / 96 * 96;
    p.tile_h = p.hout;
  } else {
    p.tile_w = Pick(rng, 0, 1) == 0 ? p.wout : 96;
    p.tile_h = Pick(rng, 1, 3);
  }
  p.prefetch_stride = Pick(rng, 0, 3) == 0 ? 0 : p.tile_h >= p.hout ? p.x_h : p.x_d;
  const int64_t taps = int64_t{p.kd} * p.kh * p.kw;
  auto w = Buffer(p.cout * p.cin * taps, rng);
  f->w.assign(w.get(), w.get() + p.cout * p.cin * taps);
  if (pairs) {  // parity 0 reads one tap along W
    for (int64_t o = 0; o < p.cout; o += 2) {
      for (int64_t t = 1; t < p.cin * taps; t += 2) f->w[o * p.cin * taps + t] = 0;
    }
  }
  // Blocks of 8, 4, 2, 1 output channels, each packed [ic][i][j][k][o].
  f->weights.reset(new float[p.cout * p.cin * taps]);
  int64_t at = 0, packed = 0;
  for (int block = kMaxBlock; block >= 1; block /= 2) {
    while (p.cout - at >= block) {
      f->oc0.push_back(at);
      f->size.push_back(block);
      f->offset.push_back(packed);
      for (int64_t ic = 0; ic < p.cin; ++ic) {
        for (int64_t t = 0; t < taps; ++t) {
          for (int o = 0; o < block; ++o) {
            f->weights[packed++] = f->w[((at + o) * p.cin + ic) * taps + t];
          }
        }
      }
      at += block;
    }
  }
  p.nblocks = static_cast<int>(f->oc0.size());
  p.block_oc0 = f->oc0.data();
  p.block_size = f->size.data();
  p.block_offset = f->offset.data();
  p.weights = f->weights.get();
  if (Pick(rng, 0, 1) == 1) {
    f->bias = Buffer(p.cout, rng);
    p.bias = f->bias.get();
  }
  p.relu = Pick(rng, 0, 1) == 1;
  p.x = f->x.get();
  f->y_len = p.batch * p.cout * p.dout * p.hout * p.wout;
  f->y.reset(new float[f->y_len]);
  if (pairs) {
    f->y_len *= 4;
    f->y = Buffer(f->y_len, rng);
    f->y_before.assign(f->y.get(), f->y.get() + f->y_len);
    p.pairs = true;
    p.dst_add = Pick(rng, 0, 1) == 1;
    p.pa = Pick(rng, 0, 1);
    p.pp = Pick(rng, 0, 1);
  }
  p.y = f->y.get();
  return f;
}

// y[b, o, d, h, w] of the forward in double.
double ForwardReference(const Forward& f, int64_t b, int64_t o, int64_t d, int64_t h, int64_t w) {
  const Problem& p = f.p;
  double sum = p.bias != nullptr ? p.bias[o] : 0.0;
  for (int64_t ic = 0; ic < p.cin; ++ic) {
    for (int i = 0; i < p.kd; ++i) {
      for (int j = 0; j < p.kh; ++j) {
        for (int k = 0; k < p.kw; ++k) {
          const int64_t id = d - p.pd + i, ih = h - p.ph + j, iw = w - p.pw + k;
          if (id < 0 || id >= p.din || ih < 0 || ih >= p.hin || iw < 0 || iw >= p.win) continue;
          sum += double{f.w[(((o * p.cin + ic) * p.kd + i) * p.kh + j) * p.kw + k]} *
                 p.x[b * p.x_b + ic * p.x_c + id * p.x_d + ih * p.x_h + iw];
        }
      }
    }
  }
  return p.relu && sum < 0 ? 0.0 : sum;
}

// The outputs of f (in y's layout, got(i) the i-th) that miss ForwardReference by more than
// tol(ref), the first three reported as failures.
template <typename Got, typename Tol>
int64_t Misses(const Forward& f, Got got, Tol tol, const std::string& what) {
  const Problem& p = f.p;
  int64_t i = 0, bad = 0;
  for (int64_t b = 0; b < p.batch; ++b) {
    for (int64_t o = 0; o < p.cout; ++o) {
      for (int64_t d = 0; d < p.dout; ++d) {
        for (int64_t h = 0; h < p.hout; ++h) {
          for (int64_t w = 0; w < p.wout; ++w, ++i) {
            const double ref = ForwardReference(f, b, o, d, h, w), y = got(i);
            if (!(std::fabs(y - ref) <= tol(ref)) && bad++ < 3) {
              ADD_FAILURE() << what << " y[" << b << "," << o << "," << d << "," << h << "," << w
                            << "] = " << y << ", expected " << ref;
            }
          }
        }
      }
    }
  }
  return bad;
}

TEST(DirectConvKernel, RowsEqualAScalarReferenceOnRandomProblems) {
  const auto isas = HostIsas();
  if (isas.empty()) GTEST_SKIP() << "no AVX2/AVX-512 on this CPU";
  std::mt19937 rng(15);
  for (int trial = 0; trial < 120; ++trial) {
    auto f = RandomForward(rng);
    const Problem& p = f->p;
    for (Isa isa : isas) {
      std::fill(f->y.get(), f->y.get() + f->y_len, std::nanf(""));
      // Two calls over a split of the items, as two threads would make them.
      const int64_t split = p.Items() / 2;
      (isa == Isa::kAvx512 ? RunRowsAvx512 : RunRowsAvx2)(p, 0, split);
      (isa == Isa::kAvx512 ? RunRowsAvx512 : RunRowsAvx2)(p, split, p.Items());
      const int64_t bad = Misses(
          *f,
          [&](int64_t i) { return double{f->y[i]}; },
          [](double ref) { return 1e-4 * (1 + std::fabs(ref)); },
          Name(isa) + " trial " + std::to_string(trial));
      ASSERT_EQ(bad, 0) << Name(isa) << " trial " << trial;
    }
  }
}

// A parity-pair problem's dst: element (b, c, 2d + pa, 2h + pp, 2w + q) is y[b, 2c + q, d, h, w]
// (ForwardReference; plus the value before the call with dst_add), every other element is
// untouched. Returns the misses (dst element i got(i), tol(ref, expected)), the first three
// reported as failures.
template <typename Got, typename Tol>
int64_t PairMisses(const Forward& f, Got got, Tol tol, const std::string& what) {
  const Problem& p = f.p;
  std::vector<char> written(f.y_len, 0);
  int64_t bad = 0;
  for (int64_t b = 0; b < p.batch; ++b) {
    for (int64_t o = 0; o < p.cout; ++o) {
      for (int64_t d = 0; d < p.dout; ++d) {
        for (int64_t h = 0; h < p.hout; ++h) {
          for (int64_t w = 0; w < p.wout; ++w) {
            const int64_t i =
                (((b * (p.cout / 2) + o / 2) * 2 * p.dout + 2 * d + p.pa) * 2 * p.hout + 2 * h +
                 p.pp) *
                    2 * p.wout +
                2 * w + o % 2;
            written[i] = 1;
            const double ref = ForwardReference(f, b, o, d, h, w);
            const double expected = ref + (p.dst_add ? f.y_before[i] : 0.0), y = got(i);
            if (!(std::fabs(y - expected) <= tol(ref, expected)) && bad++ < 3) {
              ADD_FAILURE() << what << " y[" << b << "," << o << "," << d << "," << h << "," << w
                            << "] = " << y << ", expected " << expected;
            }
          }
        }
      }
    }
  }
  for (int64_t i = 0; i < f.y_len; ++i) {
    if (!written[i] && !(got(i) == f.y_before[i]) && bad++ < 3) {
      ADD_FAILURE() << what << " dst element " << i << " changed outside the parity pair";
    }
  }
  return bad;
}

TEST(DirectConvKernel, ParityPairsEqualAScalarReferenceOnRandomProblems) {
  const auto isas = HostIsas();
  if (isas.empty()) GTEST_SKIP() << "no AVX2/AVX-512 on this CPU";
  std::mt19937 rng(26);
  for (int trial = 0; trial < 120; ++trial) {
    auto f = RandomForward(rng, /*even_cin=*/false, /*pairs=*/true);
    const Problem& p = f->p;
    for (Isa isa : isas) {
      std::copy(f->y_before.begin(), f->y_before.end(), f->y.get());
      const int64_t split = p.Items() / 2;
      (isa == Isa::kAvx512 ? RunRowsAvx512 : RunRowsAvx2)(p, 0, split);
      (isa == Isa::kAvx512 ? RunRowsAvx512 : RunRowsAvx2)(p, split, p.Items());
      const int64_t bad = PairMisses(
          *f,
          [&](int64_t i) { return double{f->y[i]}; },
          [](double, double expected) { return 1e-4 * (1 + std::fabs(expected)); },
          Name(isa) + " trial " + std::to_string(trial));
      ASSERT_EQ(bad, 0) << Name(isa) << " trial " << trial << " add " << p.dst_add;
    }
  }
}

// bf16 bits of f, rounded to nearest even (finite f), and back.
uint16_t ToBf16(float f) {
  uint32_t u = 0;
  std::memcpy(&u, &f, 4);
  return static_cast<uint16_t>((u + 0x7fffu + ((u >> 16) & 1u)) >> 16);
}
float FromBf16(uint16_t b) {
  const uint32_t u = uint32_t{b} << 16;
  float f = 0;
  std::memcpy(&f, &u, 4);
  return f;
}

// The bf16 bodies' ISA (the same check as direct_conv3d.cc's DirectConv3dTakesBf16).
bool HostHasBf16() {
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bf16");
}

// f as a bf16 problem: the inputs rounded to bf16 (so that the reference multiplies the same
// values), as bits in exact-size buffers; the packed weights [ic][t][o] as pairs [c][t][o] of
// channels 2c, 2c + 1; y16 of y's size (pairs: dst's values before the call, rounded).
struct Bf16Problem {
  std::unique_ptr<uint16_t[]> x16, y16;
  std::unique_ptr<uint32_t[]> pairs;
  std::vector<int64_t> pair_offset;
};

std::unique_ptr<Bf16Problem> ToBf16Problem(Forward& f) {
  Problem& p = f.p;
  auto b = std::make_unique<Bf16Problem>();
  b->x16.reset(new uint16_t[f.x_len]);
  for (int64_t i = 0; i < f.x_len; ++i) {
    b->x16[i] = ToBf16(f.x[i]);
    f.x[i] = FromBf16(b->x16[i]);
  }
  for (float& v : f.w) v = FromBf16(ToBf16(v));
  const int64_t taps = int64_t{p.kd} * p.kh * p.kw, n = p.cout * p.cin * taps;
  b->pairs.reset(new uint32_t[n / 2]);
  for (int nb = 0; nb < p.nblocks; ++nb) {
    const int ocb = p.block_size[nb];
    const float* w = f.weights.get() + p.block_offset[nb];
    uint32_t* out = b->pairs.get() + p.block_offset[nb] / 2;
    for (int64_t c = 0; c < p.cin / 2; ++c) {
      for (int64_t t = 0; t < taps * ocb; ++t) {
        const uint32_t even = ToBf16(w[(2 * c) * taps * ocb + t]);
        const uint32_t odd = ToBf16(w[(2 * c + 1) * taps * ocb + t]);
        out[c * taps * ocb + t] = even | odd << 16;
      }
    }
  }
  b->pair_offset = f.offset;  // in pairs
  for (int64_t& v : b->pair_offset) v /= 2;
  p.block_offset = b->pair_offset.data();
  b->y16.reset(new uint16_t[f.y_len]);
  for (float& v : f.y_before) v = FromBf16(ToBf16(v));
  for (size_t i = 0; i < f.y_before.size(); ++i) b->y16[i] = ToBf16(f.y_before[i]);
  p.x = nullptr;
  p.weights = nullptr;
  p.y = nullptr;
  p.x16 = b->x16.get();
  p.weight_pairs = b->pairs.get();
  p.y16 = b->y16.get();
  const int64_t split = p.Items() / 2;
  RunRowsAvx512Bf16(p, 0, split);
  RunRowsAvx512Bf16(p, split, p.Items());
  p.x = f.x.get();  // for ForwardReference
  return b;
}

TEST(DirectConvKernel, Bf16RowsEqualAScalarReferenceOnRandomProblems) {
  if (!HostHasBf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  std::mt19937 rng(16);
  for (int trial = 0; trial < 120; ++trial) {
    auto f = RandomForward(rng, /*even_cin=*/true);
    const auto b = ToBf16Problem(*f);
    // Half a bf16 step (at most 2^-8 relative) plus float32 sums.
    const int64_t bad = Misses(
        *f,
        [&](int64_t i) { return double{FromBf16(b->y16[i])}; },
        [](double ref) { return std::fabs(ref) / 256 + 1e-5; },
        "bf16 trial " + std::to_string(trial));
    ASSERT_EQ(bad, 0) << "trial " << trial;
  }
}

TEST(DirectConvKernel, Bf16ParityPairsEqualAScalarReferenceOnRandomProblems) {
  if (!HostHasBf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  std::mt19937 rng(27);
  for (int trial = 0; trial < 120; ++trial) {
    auto f = RandomForward(rng, /*even_cin=*/true, /*pairs=*/true);
    const auto b = ToBf16Problem(*f);
    // y rounded, then (with an add) the sum rounded: half a step of each.
    const int64_t bad = PairMisses(
        *f,
        [&](int64_t i) { return double{FromBf16(b->y16[i])}; },
        [](double ref, double expected) {
          return (std::fabs(ref) + std::fabs(expected)) / 256 + 1e-5;
        },
        "bf16 trial " + std::to_string(trial));
    ASSERT_EQ(bad, 0) << "trial " << trial << " add " << f->p.dst_add;
  }
}

// A random weight-gradient problem (x, g of exact sizes, contiguous rows); three_taps: kw = 3,
// pw = 1 always (the bf16 body's case), else half the time (the shifted three-tap rows).
struct WeightGradCase {
  WeightGradProblem p;
  std::unique_ptr<float[]> x, g;
};
bool RandomWeightGrad(std::mt19937& rng, bool three_taps, WeightGradCase& c) {
  WeightGradProblem& p = c.p;
  p.batch = Pick(rng, 1, 2);
  p.cin = Pick(rng, 1, 5);
  p.cout = Pick(rng, 1, 11);
  p.din = Pick(rng, 1, 5);
  p.hin = Pick(rng, 1, 5);
  p.win = Pick(rng, 1, three_taps ? 80 : 40);
  PickTapsAndPadding(rng, p);
  if (three_taps || Pick(rng, 0, 1) == 1) p.kw = 3, p.pw = 1;
  p.sd = p.sh = Pick(rng, 1, 2);
  p.dout = (p.din + 2 * p.pd - p.kd) / p.sd + 1;
  p.hout = (p.hin + 2 * p.ph - p.kh) / p.sh + 1;
  p.wout = p.win + 2 * p.pw - p.kw + 1 + Pick(rng, 0, 2);
  if (p.dout < 1 || p.hout < 1 || p.wout < 1) return false;
  p.rows_per_item = Pick(rng, 1, 20);
  p.x_h = p.win;
  p.x_d = p.hin * p.win;
  p.x_c = p.din * p.x_d;
  p.x_b = p.cin * p.x_c;
  p.g_h = p.wout;
  p.g_d = p.hout * p.wout;
  p.g_c = p.dout * p.g_d;
  p.g_b = p.cout * p.g_c;
  c.x = Buffer(p.batch * p.x_b, rng);
  c.g = Buffer(p.batch * p.g_b, rng);
  p.x = c.x.get();
  p.g = c.g.get();
  return true;
}

// dw against the sum in double over every output of g[..] x[..] (zero outside x).
void ExpectWeightGrad(const WeightGradCase& c, const double* dw, const std::string& what) {
  const WeightGradProblem& p = c.p;
  for (int64_t o = 0; o < p.cout; ++o) {
    for (int64_t ic = 0; ic < p.cin; ++ic) {
      for (int i = 0; i < p.kd; ++i) {
        for (int j = 0; j < p.kh; ++j) {
          for (int k = 0; k < p.kw; ++k) {
            double ref = 0;
            for (int64_t b = 0; b < p.batch; ++b) {
              for (int64_t d = 0; d < p.dout; ++d) {
                for (int64_t h = 0; h < p.hout; ++h) {
                  for (int64_t w = 0; w < p.wout; ++w) {
                    const int64_t id = d * p.sd - p.pd + i, ih = h * p.sh - p.ph + j,
                                  iw = w - p.pw + k;
                    if (id < 0 || id >= p.din || ih < 0 || ih >= p.hin || iw < 0 || iw >= p.win) {
                      continue;
                    }
                    ref += double{c.g[b * p.g_b + o * p.g_c + d * p.g_d + h * p.g_h + w]} *
                           c.x[b * p.x_b + ic * p.x_c + id * p.x_d + ih * p.x_h + iw];
                  }
                }
              }
            }
            const double got = dw[(((o * p.cin + ic) * p.kd + i) * p.kh + j) * p.kw + k];
            ASSERT_NEAR(got, ref, 1e-4 * (1 + std::fabs(ref)))
                << what << " dw[" << o << "," << ic << "," << i << "," << j << "," << k
                << "] stride " << p.sd;
          }
        }
      }
    }
  }
}

TEST(DirectConvKernel, WeightGradEqualsAScalarReferenceOnRandomProblems) {
  const auto isas = HostIsas();
  if (isas.empty()) GTEST_SKIP() << "no AVX2/AVX-512 on this CPU";
  std::mt19937 rng(14);
  int checked = 0;
  for (int trial = 0; trial < 200; ++trial) {
    WeightGradCase c;
    if (!RandomWeightGrad(rng, /*three_taps=*/false, c)) continue;
    const auto& p = c.p;
    const int64_t n = p.cout * p.cin * int64_t{p.kd} * p.kh * p.kw;
    for (Isa isa : isas) {
      std::unique_ptr<double[]> dw(new double[n]());
      const int64_t split = p.Items() / 3;
      (isa == Isa::kAvx512 ? WeightGradAvx512 : WeightGradAvx2)(p, 0, split, dw.get());
      (isa == Isa::kAvx512 ? WeightGradAvx512 : WeightGradAvx2)(p, split, p.Items(), dw.get());
      ExpectWeightGrad(c, dw.get(), Name(isa) + " trial " + std::to_string(trial));
      ++checked;
    }
  }
  EXPECT_GT(checked, 100);
}

// The bf16 body on the same problems with kw = 3, pw = 1 and rows up to 80 (partial and whole
// 32-output steps): x and g rounded to bf16, the reference multiplying the rounded values.
TEST(DirectConvKernel, Bf16WeightGradEqualsAScalarReferenceOnRandomProblems) {
  if (!HostHasBf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  std::mt19937 rng(15);
  int checked = 0;
  for (int trial = 0; trial < 200; ++trial) {
    WeightGradCase c;
    if (!RandomWeightGrad(rng, /*three_taps=*/true, c)) continue;
    auto& p = c.p;
    const int64_t nx = p.batch * p.x_b, ng = p.batch * p.g_b;
    std::unique_ptr<uint16_t[]> x16(new uint16_t[nx]), g16(new uint16_t[ng]);
    for (int64_t i = 0; i < nx; ++i) c.x[i] = FromBf16(x16[i] = ToBf16(c.x[i]));
    for (int64_t i = 0; i < ng; ++i) c.g[i] = FromBf16(g16[i] = ToBf16(c.g[i]));
    p.x = nullptr, p.g = nullptr;  // the bf16 body must not read the float32 pointers
    p.x_bf16 = x16.get();
    p.g_bf16 = g16.get();
    const int64_t n = p.cout * p.cin * int64_t{p.kd} * p.kh * 3;
    std::unique_ptr<double[]> dw(new double[n]());
    const int64_t split = p.Items() / 3;
    WeightGradAvx512Bf16(p, 0, split, dw.get());
    WeightGradAvx512Bf16(p, split, p.Items(), dw.get());
    ExpectWeightGrad(c, dw.get(), "bf16 trial " + std::to_string(trial));
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

// A non-finite input reaches only the taps that read it: x = 1 but x[19] = inf in a row of 20
// (the shifted three-tap rows, their last vector partial). Tap 0 reads x[w - 1] for w < 20 and
// never x[19] (a lane past the row's end must not multiply it by a masked zero: NaN).
TEST(DirectConvKernel, WeightGradKeepsAnInfiniteInputToTheTapsThatReadIt) {
  const auto isas = HostIsas();
  if (isas.empty()) GTEST_SKIP() << "no AVX2/AVX-512 on this CPU";
  WeightGradProblem p;
  p.batch = p.cin = p.cout = p.din = p.hin = p.dout = p.hout = 1;
  p.win = p.wout = 20;
  p.kd = p.kh = 1;
  p.pd = p.ph = 0;
  p.x_h = p.x_d = p.x_c = p.x_b = p.g_h = p.g_d = p.g_c = p.g_b = 20;
  std::unique_ptr<float[]> x(new float[20]), g(new float[20]);
  for (int i = 0; i < 20; ++i) x[i] = g[i] = 1.0f;
  x[19] = std::numeric_limits<float>::infinity();
  p.x = x.get();
  p.g = g.get();
  for (Isa isa : isas) {
    double dw[3] = {0, 0, 0};
    (isa == Isa::kAvx512 ? WeightGradAvx512 : WeightGradAvx2)(p, 0, p.Items(), dw);
    EXPECT_EQ(dw[0], 19.0) << Name(isa);
    EXPECT_TRUE(std::isinf(dw[1]) && dw[1] > 0) << Name(isa) << " " << dw[1];
    EXPECT_TRUE(std::isinf(dw[2]) && dw[2] > 0) << Name(isa) << " " << dw[2];
  }
}

TEST(DirectConvKernel, InterleaveRowStoresAndAddsBothParitiesExactlyAndDeinterleaveUndoesIt) {
  const auto isas = HostIsas();
  if (isas.empty()) GTEST_SKIP() << "no AVX2/AVX-512 on this CPU";
  std::mt19937 rng(24);
  for (int trial = 0; trial < 200; ++trial) {
    const int64_t n = Pick(rng, 0, 70);
    const bool add = trial % 2 == 1;
    const Isa isa = isas[(trial / 2) % isas.size()];
    const auto a = Buffer(n, rng), b = Buffer(n, rng), out = Buffer(2 * n, rng);
    std::vector<float> ref(out.get(), out.get() + 2 * n);
    for (int64_t i = 0; i < n; ++i) {
      ref[2 * i] = add ? ref[2 * i] + a[i] : a[i];
      ref[2 * i + 1] = add ? ref[2 * i + 1] + b[i] : b[i];
    }
    (isa == Isa::kAvx512 ? InterleaveRowAvx512 : InterleaveRowAvx2)(
        out.get(), a.get(), b.get(), n, add);
    for (int64_t i = 0; i < 2 * n; ++i) {
      ASSERT_EQ(out[i], ref[i]) << Name(isa) << " n " << n << " add " << add << " at " << i;
    }
    // The inverse takes the row apart again, into exact-size buffers.
    const auto even = Buffer(n, rng), odd = Buffer(n, rng);
    (isa == Isa::kAvx512 ? DeinterleaveRowAvx512 : DeinterleaveRowAvx2)(
        even.get(), odd.get(), out.get(), n);
    for (int64_t i = 0; i < n; ++i) {
      ASSERT_EQ(even[i], ref[2 * i]) << Name(isa) << " deinterleave n " << n << " at " << i;
      ASSERT_EQ(odd[i], ref[2 * i + 1]) << Name(isa) << " deinterleave n " << n << " at " << i;
    }
  }
}

TEST(DirectConvKernel, Bf16InterleaveRowStoresExactlyAndAddsInFloatAndDeinterleaveUndoesIt) {
  if (!HostHasBf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  std::mt19937 rng(25);
  for (int trial = 0; trial < 200; ++trial) {
    const int64_t n = Pick(rng, 0, 70);
    const bool add = trial % 2 == 1;
    auto bits = [&](int64_t count) {  // exact-size bf16 buffers of random values
      const auto f = Buffer(count, rng);
      std::unique_ptr<uint16_t[]> v(new uint16_t[count]);
      for (int64_t i = 0; i < count; ++i) v[i] = ToBf16(f[i]);
      return v;
    };
    const auto a = bits(n), b = bits(n), out = bits(2 * n);
    std::vector<uint16_t> ref(out.get(), out.get() + 2 * n);
    for (int64_t i = 0; i < n; ++i) {
      ref[2 * i] = add ? ToBf16(FromBf16(ref[2 * i]) + FromBf16(a[i])) : a[i];
      ref[2 * i + 1] = add ? ToBf16(FromBf16(ref[2 * i + 1]) + FromBf16(b[i])) : b[i];
    }
    InterleaveRowAvx512Bf16(out.get(), a.get(), b.get(), n, add);
    for (int64_t i = 0; i < 2 * n; ++i) {
      ASSERT_EQ(out[i], ref[i]) << "n " << n << " add " << add << " at " << i;
    }
    const auto even = bits(n), odd = bits(n);
    DeinterleaveRowAvx512Bf16(even.get(), odd.get(), out.get(), n);
    for (int64_t i = 0; i < n; ++i) {
      ASSERT_EQ(even[i], ref[2 * i]) << "deinterleave n " << n << " at " << i;
      ASSERT_EQ(odd[i], ref[2 * i + 1]) << "deinterleave n " << n << " at " << i;
    }
  }
}

}  // namespace
}  // namespace m3vs::model::direct_conv
