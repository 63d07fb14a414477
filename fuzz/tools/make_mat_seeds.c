/* Writes the .mat seeds of fuzz/corpus/mat/ and the hostile-size .mat files of
 * fuzz/regressions/mat/ with matio (run from the repository root):
 *   cc fuzz/tools/make_mat_seeds.c $(pkg-config --cflags --libs matio) -o /tmp/make_mat_seeds
 *   /tmp/make_mat_seeds
 * Hostile files: an ObsMask variable whose dims claim 100000^3 (10^15 elements) while the file
 * holds 8 bytes of data, uncompressed (v5) and zlib-compressed (v7 compressed). */
#include <matio.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void add(mat_t* m, const char* name, enum matio_classes c, enum matio_types t, int rank,
                size_t* dims, void* data, enum matio_compression z) {
  matvar_t* v = Mat_VarCreate(name, c, t, rank, dims, data, 0);
  if (!v || Mat_VarWrite(m, v, z) != 0) { fprintf(stderr, "cannot write %s\n", name); exit(1); }
  Mat_VarFree(v);
}

/* An ObsMask file: BB, Res, ObsMask of dims d[0..2] backed by `data` (sized for real dims r). */
static void obs(const char* path, size_t* d, size_t* r, enum matio_compression z, int as_double) {
  mat_t* m = Mat_CreateVer(path, "m3vs fuzz seed", MAT_FT_MAT5);
  if (!m) { fprintf(stderr, "cannot create %s\n", path); exit(1); }
  double bb[6] = {0, 1, 0, 1, 0, 1}, res = 0.2;
  size_t bbd[2] = {2, 3}, resd[2] = {1, 1};
  add(m, "BB", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, bbd, bb, z);
  add(m, "Res", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, resd, &res, z);
  size_t n = r[0] * r[1] * r[2];
  if (as_double) {
    double* v = calloc(n, sizeof(double));
    for (size_t i = 0; i < n; i += 3) v[i] = 1;
    add(m, "ObsMask", MAT_C_DOUBLE, MAT_T_DOUBLE, 3, r, v, z);
    free(v);
  } else {
    unsigned char* v = calloc(n, 1);
    for (size_t i = 0; i < n; i += 2) v[i] = 1;
    add(m, "ObsMask", MAT_C_UINT8, MAT_T_UINT8, 3, r, v, z);
    free(v);
  }
  Mat_Close(m);
  (void)d;
}

/* Rewrites the first occurrence of the int32 triple `from` with `to` in the file (the array
 * dimensions subelement of an uncompressed variable). */
static void patch_dims(const char* path, const int* from, const int* to) {
  FILE* f = fopen(path, "r+b");
  static unsigned char buf[1 << 20];
  size_t n = fread(buf, 1, sizeof buf, f);
  for (size_t i = 0; i + 12 <= n; i += 4) {
    if (memcmp(buf + i, from, 12) == 0) {
      memcpy(buf + i, to, 12);
      fseek(f, 0, SEEK_SET);
      fwrite(buf, 1, n, f);
      fclose(f);
      return;
    }
  }
  fprintf(stderr, "%s: dims not found\n", path);
  exit(1);
}

int main(void) {
  size_t r[3] = {4, 3, 2};
  obs("fuzz/corpus/mat/obsmask-uint8-v5.mat", r, r, MAT_COMPRESSION_NONE, 0);
  obs("fuzz/corpus/mat/obsmask-uint8-v7.mat", r, r, MAT_COMPRESSION_ZLIB, 0);
  obs("fuzz/corpus/mat/obsmask-double-v5.mat", r, r, MAT_COMPRESSION_NONE, 1);
  {
    mat_t* m = Mat_CreateVer("fuzz/corpus/mat/plane-v5.mat", "m3vs fuzz seed", MAT_FT_MAT5);
    double p[4] = {0, 0, 1, -2};
    size_t d[2] = {4, 1};
    add(m, "P", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, d, p, MAT_COMPRESSION_NONE);
    Mat_Close(m);
  }
  /* Hostile: dims 100000 x 100000 x 100000 over 8 bytes of uint8 data (uncompressed). */
  size_t s[3] = {2, 2, 2};
  obs("fuzz/regressions/mat/hostile-dims-1e15-v5.mat", s, s, MAT_COMPRESSION_NONE, 0);
  const int from[3] = {2, 2, 2}, to[3] = {100000, 100000, 100000};
  patch_dims("fuzz/regressions/mat/hostile-dims-1e15-v5.mat", from, to);
  /* Hostile, dims whose product overflows size_t: 2^31-1 cubed, int32 dims as MAT v5 stores. */
  obs("fuzz/regressions/mat/hostile-dims-overflow-v5.mat", s, s, MAT_COMPRESSION_NONE, 0);
  const int big[3] = {0x7fffffff, 0x7fffffff, 0x7fffffff};
  patch_dims("fuzz/regressions/mat/hostile-dims-overflow-v5.mat", from, big);
  return 0;
}
