/* The tile transforms of Winograd's F(4 x 4, 3 x 3) in fp32, for domadapt.nets.winograd.
 *
 * Compiled on first use (by the C compiler at hand, with OpenMP) into a shared library that Python calls
 * through ctypes; each function writes into memory its caller allocated, so a transform needs no buffer of
 * its own beyond three 6 x 6 x 64 blocks on each thread's stack. Tensors are given by a data pointer and
 * strides counted in elements (any layout); the tiles, products and their gradients are (36, P, C) contiguous,
 * C the channels. A call covers `rows` rows of tiles from row0 on, counted over all images (image i's tile row t is
 * row i th + t), so P = rows * tw tiles in the order (image, tile row, tile column): a large image's tiles can be
 * transformed a part at a time.
 *
 * The matrices are the module's: B^T (6 x 6) for the input tiles, A^T (4 x 6) for the output blocks, with the
 * interpolation points 0, 1, -1, 2, -2 and infinity.
 */
#include <stdint.h>

typedef int64_t i64;

#define CB 64 /* channels per block: one 6 x 6 tile of them is 9 KiB */

static inline int min_int(i64 a, i64 b) { return (int)(a < b ? a : b); }

/* o = B^T g: six vectors in, six out. */
static inline void bt6(float *const o[6], const float *const g[6], int cb) {
#pragma omp simd
    for (int q = 0; q < cb; q++) {
        float d0 = g[0][q], d1 = g[1][q], d2 = g[2][q], d3 = g[3][q], d4 = g[4][q], d5 = g[5][q];
        o[0][q] = 4.0f * d0 - 5.0f * d2 + d4;
        o[1][q] = -4.0f * (d1 + d2) + d3 + d4;
        o[2][q] = 4.0f * (d1 - d2) - d3 + d4;
        o[3][q] = 2.0f * (d3 - d1) - d2 + d4;
        o[4][q] = 2.0f * (d1 - d3) - d2 + d4;
        o[5][q] = 4.0f * d1 - 5.0f * d3 + d5;
    }
}

/* o = B g (the adjoint of bt6). */
static inline void b6(float *const o[6], const float *const g[6], int cb) {
#pragma omp simd
    for (int q = 0; q < cb; q++) {
        float g0 = g[0][q], g1 = g[1][q], g2 = g[2][q], g3 = g[3][q], g4 = g[4][q], g5 = g[5][q];
        o[0][q] = 4.0f * g0;
        o[1][q] = 4.0f * (g2 - g1 + g5) + 2.0f * (g4 - g3);
        o[2][q] = -5.0f * g0 - 4.0f * (g1 + g2) - g3 - g4;
        o[3][q] = g1 - g2 + 2.0f * (g3 - g4) - 5.0f * g5;
        o[4][q] = g0 + g1 + g2 + g3 + g4;
        o[5][q] = g5;
    }
}

/* o = A^T g: six vectors in, four out. */
static inline void at4(float *const o[4], const float *const g[6], int cb) {
#pragma omp simd
    for (int q = 0; q < cb; q++) {
        float m0 = g[0][q], m1 = g[1][q], m2 = g[2][q], m3 = g[3][q], m4 = g[4][q], m5 = g[5][q];
        float s12 = m1 + m2, d12 = m1 - m2, s34 = m3 + m4, d34 = m3 - m4;
        o[0][q] = m0 + s12 + s34;
        o[1][q] = d12 + 2.0f * d34;
        o[2][q] = s12 + 4.0f * s34;
        o[3][q] = d12 + 8.0f * d34 + m5;
    }
}

/* o = A g (the adjoint of at4): four vectors in, six out. */
static inline void a6(float *const o[6], const float *const g[4], int cb) {
#pragma omp simd
    for (int q = 0; q < cb; q++) {
        float g0 = g[0][q], g1 = g[1][q], g2 = g[2][q], g3 = g[3][q];
        float e = g0 + g2, e4 = g0 + 4.0f * g2;
        o[0][q] = g0;
        o[1][q] = e + g1 + g3;
        o[2][q] = e - g1 - g3;
        o[3][q] = e4 + 2.0f * g1 + 8.0f * g3;
        o[4][q] = e4 - 2.0f * g1 - 8.0f * g3;
        o[5][q] = g3;
    }
}

/* Whether rows r0 .. r0 + rows - 1 and columns c0 .. c0 + cols - 1 lie inside an h x w image. */
static inline int inside(i64 r0, i64 c0, int rows, int cols, i64 h, i64 w) {
    return r0 >= 0 && c0 >= 0 && r0 + rows <= h && c0 + cols <= w;
}

/* v (36, P, C) = B^T d B of every 6 x 6 tile (stride 4) of x (N, C, h, w) zero-padded by ph rows above and pw
 * columns left (and as many as the th x tw tiles need below and right): tile (t, u) starts at row 4 t - ph and
 * column 4 u - pw. */
void wg_input_transform(const float *x, i64 c, i64 h, i64 w, i64 sn, i64 sc, i64 sh, i64 sw, i64 ph, i64 pw,
                        i64 th, i64 tw, i64 row0, i64 rows, float *v, int threads) {
    const i64 tiles = rows * tw;
#pragma omp parallel for num_threads(threads) schedule(static)
    for (i64 p = 0; p < tiles; p++) {
        float buf[36 * CB], tmp[36 * CB];
        const i64 row = row0 + p / tw, img = row / th, r0 = 4 * (row % th) - ph, c0 = 4 * (p % tw) - pw;
        const int whole = inside(r0, c0, 6, 6, h, w), direct = whole && sc == 1;
        const float *base = x + img * sn + r0 * sh + c0 * sw; /* only read at positions inside the image */
        for (i64 ch = 0; ch < c; ch += CB) {
            const int cb = min_int(CB, c - ch);
            const float *g[6];
            float *o[6];
            if (!direct) { /* gather the block's channels into a buffer, zeros outside the image; channel by
                              * channel, so that a contiguous (N, C, H, W) input is read along its rows */
                for (int q = 0; q < cb; q++)
                    for (int i = 0; i < 6; i++)
                        for (int j = 0; j < 6; j++)
                            buf[(i * 6 + j) * CB + q] = whole || inside(r0 + i, c0 + j, 1, 1, h, w)
                                                            ? base[(ch + q) * sc + i * sh + j * sw] : 0.0f;
            }
            for (int j = 0; j < 6; j++) { /* along the rows, column by column */
                for (int i = 0; i < 6; i++) {
                    g[i] = direct ? base + i * sh + j * sw + ch : buf + (i * 6 + j) * CB;
                    o[i] = tmp + (i * 6 + j) * CB;
                }
                bt6(o, g, cb);
            }
            for (int a = 0; a < 6; a++) { /* along the columns, into the tiles */
                for (int j = 0; j < 6; j++) {
                    g[j] = tmp + (a * 6 + j) * CB;
                    o[j] = v + ((a * 6 + j) * tiles + p) * c + ch;
                }
                bt6(o, g, cb);
            }
        }
    }
}

/* dx (N, C, h, w) += B dV B^T of every tile, the overlapping tiles summed, the padding dropped. Tile rows of one
 * parity do not overlap (4 rows apart, 6 rows tall), so each parity's rows run in parallel, a row's tiles in order. */
void wg_input_transform_adjoint(const float *dv, i64 c, i64 h, i64 w, i64 ph, i64 pw, i64 th, i64 tw,
                                i64 row0, i64 rows, float *dx, i64 sn, i64 sc, i64 sh, i64 sw, int threads) {
    const i64 tiles = rows * tw, half = (rows + 1) / 2;
#pragma omp parallel num_threads(threads)
    for (int parity = 0; parity < 2; parity++) {
#pragma omp for schedule(static)
        for (i64 r = 0; r < half; r++) {
            float tmp[36 * CB], out[36 * CB];
            const i64 local = 2 * r + parity, img = (row0 + local) / th, t = (row0 + local) % th;
            if (local >= rows) continue;
            for (i64 u = 0; u < tw; u++) {
                const i64 p = local * tw + u, r0 = 4 * t - ph, c0 = 4 * u - pw;
                const int whole = inside(r0, c0, 6, 6, h, w);
                float *base = dx + img * sn + r0 * sh + c0 * sw; /* only written inside the image */
                for (i64 ch = 0; ch < c; ch += CB) {
                    const int cb = min_int(CB, c - ch);
                    const float *g[6];
                    float *o[6];
                    for (int b = 0; b < 6; b++) { /* along the tiles' first axis */
                        for (int a = 0; a < 6; a++) {
                            g[a] = dv + ((a * 6 + b) * tiles + p) * c + ch;
                            o[a] = tmp + (a * 6 + b) * CB;
                        }
                        b6(o, g, cb);
                    }
                    for (int i = 0; i < 6; i++) { /* along the second */
                        for (int b = 0; b < 6; b++) {
                            g[b] = tmp + (i * 6 + b) * CB;
                            o[b] = out + (i * 6 + b) * CB;
                        }
                        b6(o, g, cb);
                    }
                    if (sc == 1) {
                        for (int i = 0; i < 6; i++)
                            for (int j = 0; j < 6; j++) {
                                if (!whole && !inside(r0 + i, c0 + j, 1, 1, h, w)) continue;
                                float *dst = base + i * sh + j * sw + ch;
                                const float *src = out + (i * 6 + j) * CB;
#pragma omp simd
                                for (int q = 0; q < cb; q++) dst[q] += src[q];
                            }
                    } else { /* channel by channel: along the rows of a contiguous (N, C, H, W) gradient */
                        for (int q = 0; q < cb; q++)
                            for (int i = 0; i < 6; i++)
                                for (int j = 0; j < 6; j++)
                                    if (whole || inside(r0 + i, c0 + j, 1, 1, h, w))
                                        base[(ch + q) * sc + i * sh + j * sw] += out[(i * 6 + j) * CB + q];
                    }
                }
            }
        }
    }
}

/* y (N, K, ho, wo) = A^T M A of the products m (36, P, K), plus bias (NULL: none); block (t, u) is rows 4 t to
 * 4 t + 3 and columns 4 u to 4 u + 3, cut at the output's edge. */
void wg_output_transform(const float *m, const float *bias, i64 k, i64 ho, i64 wo, i64 th, i64 tw, i64 row0,
                         i64 rows, float *y, i64 sn, i64 sk, i64 sh, i64 sw, int threads) {
    const i64 tiles = rows * tw;
#pragma omp parallel for num_threads(threads) schedule(static)
    for (i64 p = 0; p < tiles; p++) {
        float tmp[24 * CB], out[16 * CB];
        const i64 row = row0 + p / tw, img = row / th, r0 = 4 * (row % th), c0 = 4 * (p % tw);
        const int brows = min_int(4, ho - r0), bcols = min_int(4, wo - c0);
        float *base = y + img * sn + r0 * sh + c0 * sw;
        for (i64 k0 = 0; k0 < k; k0 += CB) {
            const int kb = min_int(CB, k - k0);
            const float *g[6];
            float *o[4];
            for (int b = 0; b < 6; b++) {
                for (int a = 0; a < 6; a++) g[a] = m + ((a * 6 + b) * tiles + p) * k + k0;
                for (int r = 0; r < 4; r++) o[r] = tmp + (r * 6 + b) * CB;
                at4(o, g, kb);
            }
            for (int r = 0; r < 4; r++) {
                for (int b = 0; b < 6; b++) g[b] = tmp + (r * 6 + b) * CB;
                for (int s = 0; s < 4; s++) o[s] = out + (r * 4 + s) * CB;
                at4(o, g, kb);
            }
            if (sk == 1) {
                for (int r = 0; r < brows; r++)
                    for (int s = 0; s < bcols; s++) {
                        float *dst = base + r * sh + s * sw + k0;
                        const float *src = out + (r * 4 + s) * CB;
                        if (bias) {
#pragma omp simd
                            for (int q = 0; q < kb; q++) dst[q] = src[q] + bias[k0 + q];
                        } else {
#pragma omp simd
                            for (int q = 0; q < kb; q++) dst[q] = src[q];
                        }
                    }
            } else { /* channel by channel: along the rows of a contiguous (N, K, H, W) output */
                for (int q = 0; q < kb; q++) {
                    const float add = bias ? bias[k0 + q] : 0.0f;
                    for (int r = 0; r < brows; r++)
                        for (int s = 0; s < bcols; s++)
                            base[(k0 + q) * sk + r * sh + s * sw] = out[(r * 4 + s) * CB + q] + add;
                }
            }
        }
    }
}

/* dm (36, P, K) = A dY A^T of every 4 x 4 block of dy (N, K, ho, wo), zeros past the output's edge. */
void wg_output_transform_adjoint(const float *dy, i64 k, i64 ho, i64 wo, i64 sn, i64 sk, i64 sh, i64 sw,
                                 i64 th, i64 tw, i64 row0, i64 rows, float *dm, int threads) {
    const i64 tiles = rows * tw;
#pragma omp parallel for num_threads(threads) schedule(static)
    for (i64 p = 0; p < tiles; p++) {
        float buf[16 * CB], tmp[24 * CB];
        const i64 row = row0 + p / tw, img = row / th, r0 = 4 * (row % th), c0 = 4 * (p % tw);
        const int brows = min_int(4, ho - r0), bcols = min_int(4, wo - c0);
        const int direct = brows == 4 && bcols == 4 && sk == 1;
        const float *base = dy + img * sn + r0 * sh + c0 * sw;
        for (i64 k0 = 0; k0 < k; k0 += CB) {
            const int kb = min_int(CB, k - k0);
            const float *g[4];
            float *o[6];
            if (!direct) { /* channel by channel, zeros past the edge */
                for (int q = 0; q < kb; q++)
                    for (int r = 0; r < 4; r++)
                        for (int s = 0; s < 4; s++)
                            buf[(r * 4 + s) * CB + q] = r < brows && s < bcols ? base[(k0 + q) * sk + r * sh + s * sw]
                                                                              : 0.0f;
            }
            for (int s = 0; s < 4; s++) {
                for (int r = 0; r < 4; r++) g[r] = direct ? base + r * sh + s * sw + k0 : buf + (r * 4 + s) * CB;
                for (int a = 0; a < 6; a++) o[a] = tmp + (a * 4 + s) * CB;
                a6(o, g, kb);
            }
            for (int a = 0; a < 6; a++) {
                for (int s = 0; s < 4; s++) g[s] = tmp + (a * 4 + s) * CB;
                for (int b = 0; b < 6; b++) o[b] = dm + ((a * 6 + b) * tiles + p) * k + k0;
                a6(o, g, kb);
            }
        }
    }
}
