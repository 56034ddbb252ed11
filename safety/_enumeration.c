/* The enumeration's sampling in C (safety/enumeration.py): uniform points in boxes, the policy's
 * MLP on them in float32, and the property's margin, fused per block of samples; the "distr"
 * split of boxes from their samples; and the points a child inherits from its ancestors.
 *
 * In torch the forward pass of a 64 x 64 tanh policy costs 0.6-0.8 us a sample here, two thirds
 * of it tanh, and the enumeration spent most of its time there. Here a block of 32 samples goes
 * through each layer four outputs by half a block at a time, eight independent chains of FMAs
 * (GCC/clang vector types, compiled for AVX2 + FMA where the CPU has it, plain SSE2 otherwise),
 * tanh is a rational approximation (error below 4e-7 against float64 tanh, which the tests hold
 * it to), and the points are drawn by xoshiro128++ from a seed per box that the caller draws from
 * its numpy generator. The network the tests compare against is safety/enumeration.py's
 * Network.__call__ (torch), the split its _split (numpy).
 *
 * The network arrives packed (Network.kernel_args): dims int32 [d, layers, rows, widths...,
 * acts...], params float32 [mean (d), scale (d), clip_obs, per layer W (out x in, row-major) and
 * b, action low (out), high (out)], cond float64 [A (rows x out), b (rows)]. A sample is unsafe
 * where min_j (A a - b)_j > 0, a = clip(mlp(clip((x - mean) * scale, +-clip_obs)), low, high). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* release every buffer a call parsed */
static void release_buffers(Py_buffer *const *bufs, size_t n) {
  for (size_t i = 0; i < n; i++) PyBuffer_Release(bufs[i]);
}
#define RELEASE(...) \
  release_buffers((Py_buffer *const[]){__VA_ARGS__}, sizeof((Py_buffer *const[]){__VA_ARGS__}) / sizeof(Py_buffer *))

#define BLOCK 32 /* samples per pass through the layers: 4 vectors of 8 floats */
#define MAX_LAYERS 16
#define MAX_CUTS 8 /* sides in which a box may differ from an ancestor (each split cuts one) */

typedef float v8 __attribute__((vector_size(32)));
typedef int32_t v8i __attribute__((vector_size(32)));

/* where mask (a comparison's all-ones lanes): a, else b */
#define blend(mask, a, b) ((v8)(((v8i)(mask) & (v8i)(a)) | (~(v8i)(mask) & (v8i)(b))))

#if defined(__x86_64__) && defined(__linux__) && defined(__GNUC__) && !defined(__clang__)
#define MULTIVERSION __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define MULTIVERSION
#endif

enum { ACT_IDENTITY = 0, ACT_TANH = 1, ACT_RELU = 2 };

typedef struct {
  int d, layers, rows, out, widest;
  int width[MAX_LAYERS + 1];
  int act[MAX_LAYERS];
  const float *mean, *scale, *W[MAX_LAYERS], *b[MAX_LAYERS], *low, *high;
  float clip;
  const double *A, *bvec;
} Net;

/* read the packed network; 0, or -1 with an error set */
static int net_parse(Net *net, const Py_buffer *dims, const Py_buffer *params, const Py_buffer *cond) {
  const int32_t *di = dims->buf;
  Py_ssize_t nd = dims->len / (Py_ssize_t)sizeof(int32_t);
  if (nd < 3 || di[1] < 1 || di[1] > MAX_LAYERS || nd != 3 + (di[1] + 1) + (di[1] - 1)) {
    PyErr_SetString(PyExc_ValueError, "dims: expected [d, layers (1..16), rows, widths..., activations...]");
    return -1;
  }
  net->d = di[0], net->layers = di[1], net->rows = di[2];
  net->widest = 0;
  for (int l = 0; l <= net->layers; l++) {
    net->width[l] = di[3 + l];
    if (net->width[l] < 1) {
      PyErr_SetString(PyExc_ValueError, "dims: every width must be >= 1");
      return -1;
    }
    if (net->width[l] > net->widest) net->widest = net->width[l];
  }
  if (net->width[0] != net->d) {
    PyErr_SetString(PyExc_ValueError, "dims: the first width must be the input size");
    return -1;
  }
  for (int l = 0; l + 1 < net->layers; l++) {
    net->act[l] = di[4 + net->layers + l];
    if (net->act[l] < ACT_IDENTITY || net->act[l] > ACT_RELU) {
      PyErr_SetString(PyExc_ValueError, "dims: activation codes are 0 (identity), 1 (tanh), 2 (relu)");
      return -1;
    }
  }
  net->out = net->width[net->layers];
  Py_ssize_t need = 2 * (Py_ssize_t)net->d + 1 + 2 * (Py_ssize_t)net->out;
  for (int l = 0; l < net->layers; l++) need += (Py_ssize_t)net->width[l + 1] * (net->width[l] + 1);
  if (params->len != need * (Py_ssize_t)sizeof(float)) {
    PyErr_Format(PyExc_ValueError, "params: expected %zd float32 values, got %zd bytes", need, params->len);
    return -1;
  }
  if (net->rows < 1 || cond->len != (Py_ssize_t)net->rows * (net->out + 1) * (Py_ssize_t)sizeof(double)) {
    PyErr_SetString(PyExc_ValueError, "cond: expected rows x (out + 1) float64 values (A, then b)");
    return -1;
  }
  const float *p = params->buf;
  net->mean = p, p += net->d;
  net->scale = p, p += net->d;
  net->clip = *p++;
  for (int l = 0; l < net->layers; l++) {
    net->W[l] = p, p += (Py_ssize_t)net->width[l + 1] * net->width[l];
    net->b[l] = p, p += net->width[l + 1];
  }
  net->low = p, p += net->out;
  net->high = p;
  net->A = cond->buf;
  net->bvec = net->A + (Py_ssize_t)net->rows * net->out;
  return 0;
}

/* tanh of n floats (n a multiple of 8) in place: a rational approximation on [-9, 9] (odd 13 /
 * even 6 degree; error < 4e-7 against float64 tanh), the input clamped to that range first */
#define TANH_RATIONAL(x)                                                       \
  do {                                                                         \
    v8 x2 = x * x;                                                             \
    v8 p = x2 * -2.76076847742355e-16f + 2.00018790482477e-13f;                \
    p = p * x2 + -8.60467152213735e-11f;                                       \
    p = p * x2 + 5.12229709037114e-08f;                                        \
    p = p * x2 + 1.48572235717979e-05f;                                        \
    p = p * x2 + 6.37261928875436e-04f;                                        \
    p = p * x2 + 4.89352455891786e-03f;                                        \
    v8 q = x2 * 1.19825839466702e-06f + 1.18534705686654e-04f;                 \
    q = q * x2 + 2.26843463243900e-03f;                                        \
    q = q * x2 + 4.89352518554385e-03f;                                        \
    x = x * p / q;                                                             \
  } while (0)

static void tanh_generic(float *y, int n) {
  v8 *v = (v8 *)y;
  const v8 top = {9, 9, 9, 9, 9, 9, 9, 9}, bottom = -top;
  for (int k = 0; k < n / 8; k++) {
    v8 x = v[k];
    x = blend(x > top, top, x);
    x = blend(x < bottom, bottom, x);
    TANH_RATIONAL(x);
    v[k] = x;
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
/* the same with AVX2's min and max for the clamp (the masks cost a third of the time) */
__attribute__((target("avx2,fma"))) static void tanh_avx2(float *y, int n) {
  const __m256 top = _mm256_set1_ps(9.0f), bottom = _mm256_set1_ps(-9.0f);
  for (int k = 0; k < n; k += 8) {
    v8 x = (v8)_mm256_max_ps(_mm256_min_ps(_mm256_load_ps(y + k), top), bottom);
    TANH_RATIONAL(x);
    _mm256_store_ps(y + k, (__m256)x);
  }
}
#endif

static void (*tanh_block)(float *, int) = tanh_generic; /* tanh_avx2 where the CPU has it (module init) */

/* y (out x BLOCK) = act(W x + b), x (in x BLOCK); four outputs by half a block at a time (eight
 * chains of FMAs, two loads and four broadcasts for eight of them: 94 % of this CPU's FMA peak
 * against 76 % for two outputs by the whole block), the rest two and one at a time */
MULTIVERSION
static void dense(const float *W, const float *b, int in, int out, const float *x, float *y, int act) {
  int o = 0;
  for (; o + 3 < out; o += 4) {
    const float *w0 = W + (size_t)o * in, *w1 = w0 + in, *w2 = w1 + in, *w3 = w2 + in;
    for (int half = 0; half < BLOCK; half += 16) {
      v8 a0 = {0}, a1 = {0}, c0 = {0}, c1 = {0}, e0 = {0}, e1 = {0}, f0 = {0}, f1 = {0};
      for (int i = 0; i < in; i++) {
        const v8 *xi = (const v8 *)(x + (size_t)i * BLOCK + half);
        v8 x0 = xi[0], x1 = xi[1];
        float s0 = w0[i], s1 = w1[i], s2 = w2[i], s3 = w3[i];
        a0 += s0 * x0, a1 += s0 * x1, c0 += s1 * x0, c1 += s1 * x1;
        e0 += s2 * x0, e1 += s2 * x1, f0 += s3 * x0, f1 += s3 * x1;
      }
      v8 *y0 = (v8 *)(y + (size_t)o * BLOCK + half), *y1 = (v8 *)(y + (size_t)(o + 1) * BLOCK + half);
      v8 *y2 = (v8 *)(y + (size_t)(o + 2) * BLOCK + half), *y3 = (v8 *)(y + (size_t)(o + 3) * BLOCK + half);
      y0[0] = a0 + b[o], y0[1] = a1 + b[o], y1[0] = c0 + b[o + 1], y1[1] = c1 + b[o + 1];
      y2[0] = e0 + b[o + 2], y2[1] = e1 + b[o + 2], y3[0] = f0 + b[o + 3], y3[1] = f1 + b[o + 3];
    }
  }
  for (; o + 1 < out; o += 2) {
    const float *w0 = W + (size_t)o * in, *w1 = w0 + in;
    v8 a0 = {0}, a1 = {0}, a2 = {0}, a3 = {0}, c0 = {0}, c1 = {0}, c2 = {0}, c3 = {0};
    for (int i = 0; i < in; i++) {
      const v8 *xi = (const v8 *)(x + (size_t)i * BLOCK);
      v8 x0 = xi[0], x1 = xi[1], x2 = xi[2], x3 = xi[3];
      float s0 = w0[i], s1 = w1[i];
      a0 += s0 * x0, a1 += s0 * x1, a2 += s0 * x2, a3 += s0 * x3;
      c0 += s1 * x0, c1 += s1 * x1, c2 += s1 * x2, c3 += s1 * x3;
    }
    v8 *y0 = (v8 *)(y + (size_t)o * BLOCK), *y1 = (v8 *)(y + (size_t)(o + 1) * BLOCK);
    y0[0] = a0 + b[o], y0[1] = a1 + b[o], y0[2] = a2 + b[o], y0[3] = a3 + b[o];
    y1[0] = c0 + b[o + 1], y1[1] = c1 + b[o + 1], y1[2] = c2 + b[o + 1], y1[3] = c3 + b[o + 1];
  }
  for (; o < out; o++) {
    const float *w0 = W + (size_t)o * in;
    v8 a0 = {0}, a1 = {0}, a2 = {0}, a3 = {0};
    for (int i = 0; i < in; i++) {
      const v8 *xi = (const v8 *)(x + (size_t)i * BLOCK);
      float s0 = w0[i];
      a0 += s0 * xi[0], a1 += s0 * xi[1], a2 += s0 * xi[2], a3 += s0 * xi[3];
    }
    v8 *y0 = (v8 *)(y + (size_t)o * BLOCK);
    y0[0] = a0 + b[o], y0[1] = a1 + b[o], y0[2] = a2 + b[o], y0[3] = a3 + b[o];
  }
  if (act == ACT_TANH)
    tanh_block(y, out * BLOCK);
  else if (act == ACT_RELU) {
    v8 *v = (v8 *)y;
    const v8 zero = {0};
    for (int k = 0; k < out * BLOCK / 8; k++) v[k] = blend(v[k] > zero, v[k], zero);
  }
}

MULTIVERSION
/* margins of BLOCK samples, x (d x BLOCK, normalised in place) -> g[BLOCK]; a, bufs: scratch */
static void block_margins(const Net *net, float *x, float *buf0, float *buf1, double *g) {
  const float *in = x;
  float *bufs[2] = {buf0, buf1};
  for (int l = 0; l < net->layers; l++) {
    float *outbuf = bufs[l & 1];
    dense(net->W[l], net->b[l], net->width[l], net->width[l + 1], in, outbuf,
          l + 1 < net->layers ? net->act[l] : ACT_IDENTITY);
    in = outbuf;
  }
  for (int s = 0; s < BLOCK; s++) {
    double least = INFINITY;
    for (int r = 0; r < net->rows; r++) {
      double v = -net->bvec[r];
      for (int j = 0; j < net->out; j++) {
        float a = in[(size_t)j * BLOCK + s];
        a = a > net->low[j] ? a : net->low[j];
        a = a < net->high[j] ? a : net->high[j];
        v += net->A[(size_t)r * net->out + j] * (double)a;
      }
      if (v < least) least = v;
    }
    g[s] = least;
  }
}

/* normalise the inputs of a block: x (d x BLOCK) */
MULTIVERSION
static void block_normalise(const Net *net, float *x) {
  for (int i = 0; i < net->d; i++) {
    float m = net->mean[i], sc = net->scale[i], c = net->clip;
    float *xi = x + (size_t)i * BLOCK;
    for (int s = 0; s < BLOCK; s++) {
      float v = (xi[s] - m) * sc;
      v = v > c ? c : v;
      v = v < -c ? -c : v;
      xi[s] = v;
    }
  }
}

/* xoshiro128++ (Blackman and Vigna) in eight lanes, each seeded by splitmix64 from the seed */
typedef uint32_t v8u __attribute__((vector_size(32)));

typedef struct {
  v8u s[4];
} Rng;

static uint64_t splitmix64(uint64_t *z) {
  uint64_t r = (*z += 0x9e3779b97f4a7c15ULL);
  r = (r ^ (r >> 30)) * 0xbf58476d1ce4e5b9ULL;
  r = (r ^ (r >> 27)) * 0x94d049bb133111ebULL;
  return r ^ (r >> 31);
}

static void rng_seed(Rng *rng, uint64_t seed) {
  for (int lane = 0; lane < 8; lane++) {
    uint64_t a = splitmix64(&seed), b = splitmix64(&seed);
    rng->s[0][lane] = (uint32_t)a, rng->s[1][lane] = (uint32_t)(a >> 32);
    rng->s[2][lane] = (uint32_t)b, rng->s[3][lane] = (uint32_t)(b >> 32);
  }
}

#define ROTL(x, k) (((x) << (k)) | ((x) >> (32 - (k))))

/* eight uniforms in [0, 1) in steps of 2^-24, as numpy's float32 draws, into *out */
static inline void rng_uniform8(Rng *rng, v8 *out) {
  v8u *s = rng->s;
  v8u r = ROTL(s[0] + s[3], 7) + s[0], t = s[1] << 9;
  s[2] ^= s[0], s[3] ^= s[1], s[1] ^= s[2], s[0] ^= s[3], s[2] ^= t, s[3] = ROTL(s[3], 11);
  v8i top = (v8i)(r >> 8); /* < 2^24: exact as float, and as a signed integer */
  *out = __builtin_convertvector(top, v8) * 0x1.0p-24f;
}

typedef struct {
  Net net;
  float *x, *buf0, *buf1, *lo32, *w32;
  double g[BLOCK];
} Work;

static int work_open(Work *w) {
  w->x = aligned_alloc(64, sizeof(float) * (size_t)w->net.d * BLOCK);
  w->buf0 = aligned_alloc(64, sizeof(float) * (size_t)w->net.widest * BLOCK);
  w->buf1 = aligned_alloc(64, sizeof(float) * (size_t)w->net.widest * BLOCK);
  w->lo32 = malloc(sizeof(float) * (size_t)w->net.d);
  w->w32 = malloc(sizeof(float) * (size_t)w->net.d);
  if (!w->x || !w->buf0 || !w->buf1 || !w->lo32 || !w->w32) {
    PyErr_NoMemory();
    return -1;
  }
  return 0;
}

static void work_close(Work *w) {
  free(w->x), free(w->buf0), free(w->buf1), free(w->lo32), free(w->w32);
}

/* BLOCK points of box (lo32, w32) into w->x (d x BLOCK) and, if points, rows of points (n x d)
 * for the first n; then their margins into w->g */
/* BLOCK uniform points of the box (lo32, w32) into x (d x BLOCK): the order in which a box's
 * points come from its seed, which inherit() replays */
MULTIVERSION
static void fill_block(Rng *rng, const float *lo32, const float *w32, int d, float *x) {
  for (int i = 0; i < d; i++) {
    v8 *xi = (v8 *)(x + (size_t)i * BLOCK);
    for (int q = 0; q < BLOCK / 8; q++) {
      v8 u;
      rng_uniform8(rng, &u);
      xi[q] = lo32[i] + w32[i] * u;
    }
  }
}

/* BLOCK points of the current box into w->x and, if points, rows of points (n x d) for the first
 * n; then their margins into w->g */
static void sample_block(Work *w, Rng *rng, float *points, int n) {
  int d = w->net.d;
  fill_block(rng, w->lo32, w->w32, d, w->x);
  if (points)
    for (int s = 0; s < n; s++)
      for (int i = 0; i < d; i++) points[(size_t)s * d + i] = w->x[(size_t)i * BLOCK + s];
  block_normalise(&w->net, w->x);
  block_margins(&w->net, w->x, w->buf0, w->buf1, w->g);
}

static int check_boxes(const Py_buffer *lo, const Py_buffer *hi, int d, Py_ssize_t *k) {
  if (lo->len != hi->len || lo->len % ((Py_ssize_t)d * (Py_ssize_t)sizeof(double))) {
    PyErr_SetString(PyExc_ValueError, "lo, hi: expected two (k, d) float64 arrays");
    return -1;
  }
  *k = lo->len / ((Py_ssize_t)d * (Py_ssize_t)sizeof(double));
  return 0;
}

static void box_floats(int d, const double *lo, const double *hi, float *lo32, float *w32) {
  for (int i = 0; i < d; i++) {
    lo32[i] = (float)lo[i];
    w32[i] = (float)(hi[i] - lo[i]);
  }
}

static void box_start(Work *w, const double *lo, const double *hi) { box_floats(w->net.d, lo, hi, w->lo32, w->w32); }

static int check_seeds(const Py_buffer *seeds, const Py_buffer *counts, Py_ssize_t k, const char *what) {
  if (seeds->len != k * (Py_ssize_t)sizeof(uint64_t) || counts->len != k * (Py_ssize_t)sizeof(int64_t)) {
    PyErr_Format(PyExc_ValueError, "seeds (k,) uint64 and %s (k,) int64 must match the k boxes", what);
    return -1;
  }
  return 0;
}

/* draw(dims, params, cond, lo, hi, seeds, start, points, unsafe, tally): uniform points in each
 * box b, from its own seed, into points[b, start[b]:] ((k, count, d) float32) and whether each is
 * unsafe into unsafe[b, start[b]:] ((k, count) uint8); what is before start (inherited points)
 * is left alone. tally (k, 2) int64: the unsafe points among the fresh ones, and among all */
static PyObject *py_draw(PyObject *self, PyObject *args) {
  Py_buffer dims, params, cond, lo, hi, seeds, start, points, unsafe, tally;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*w*w*w*", &dims, &params, &cond, &lo, &hi, &seeds, &start, &points,
                        &unsafe, &tally))
    return NULL;
  Work w = {0};
  PyObject *result = NULL;
  Py_ssize_t k;
  if (net_parse(&w.net, &dims, &params, &cond) < 0 || check_boxes(&lo, &hi, w.net.d, &k) < 0 ||
      check_seeds(&seeds, &start, k, "start") < 0)
    goto done;
  Py_ssize_t count = k ? unsafe.len / k : 0;
  if (k == 0 || unsafe.len != k * count || points.len != k * count * w.net.d * (Py_ssize_t)sizeof(float) ||
      tally.len != 2 * k * (Py_ssize_t)sizeof(int64_t)) {
    PyErr_SetString(PyExc_ValueError, "points (k, count, d) float32, unsafe (k, count) uint8, tally (k, 2) int64 must match");
    goto done;
  }
  const int64_t *first = start.buf;
  for (Py_ssize_t b = 0; b < k; b++)
    if (first[b] < 0 || first[b] > count) {
      PyErr_SetString(PyExc_ValueError, "start: every entry must be in [0, count]");
      goto done;
    }
  if (work_open(&w) < 0) goto done;
  Py_BEGIN_ALLOW_THREADS;
  for (Py_ssize_t b = 0; b < k; b++) {
    Rng rng;
    rng_seed(&rng, ((const uint64_t *)seeds.buf)[b]);
    box_start(&w, (const double *)lo.buf + b * w.net.d, (const double *)hi.buf + b * w.net.d);
    float *pts = (float *)points.buf + ((size_t)b * count + first[b]) * w.net.d;
    uint8_t *flags = (uint8_t *)unsafe.buf + (size_t)b * count + first[b];
    Py_ssize_t fresh = count - first[b];
    int64_t fresh_unsafe = 0, all_unsafe = 0;
    for (Py_ssize_t s0 = 0; s0 < fresh; s0 += BLOCK) {
      int n = fresh - s0 < BLOCK ? (int)(fresh - s0) : BLOCK;
      sample_block(&w, &rng, pts + (size_t)s0 * w.net.d, n);
      for (int s = 0; s < n; s++) fresh_unsafe += flags[s0 + s] = w.g[s] > 0.0;
    }
    for (Py_ssize_t s = 0; s < first[b]; s++) all_unsafe += flags[s - first[b]] != 0;
    ((int64_t *)tally.buf)[2 * b] = fresh_unsafe;
    ((int64_t *)tally.buf)[2 * b + 1] = fresh_unsafe + all_unsafe;
  }
  Py_END_ALLOW_THREADS;
  result = Py_NewRef(Py_None);
done:
  work_close(&w);
  RELEASE(&dims, &params, &cond, &lo, &hi, &seeds, &start, &points, &unsafe, &tally);
  return result;
}

/* inherit(lo, hi, parent_lo, parent_hi, parent_seed, parent_fresh, parent_offset, parent_flags, cap,
 * points, unsafe, inherited): for each box b, an ancestor's parent_fresh[b] fresh points (drawn by
 * draw() from parent_seed[b] in the ancestor's box, after parent_offset[b] inherited ones) are
 * drawn again and those inside b (which splits made from the ancestor: p >= lo where b's lo is
 * not the ancestor's, p < hi where b's hi is not) are appended to points[b] after the
 * inherited[b] already there, with their labels parent_flags[b, parent_offset[b] + s] ((k, m):
 * the ancestor's screen labels) into unsafe[b], until cap; inherited[b] counts them all. No
 * network is run. */
static PyObject *py_inherit(PyObject *self, PyObject *args) {
  Py_buffer lo, hi, plo, phi, pseed, pfresh, poffset, pflags, points, unsafe, inherited;
  int d, cap;
  if (!PyArg_ParseTuple(args, "iy*y*y*y*y*y*y*y*iw*w*w*", &d, &lo, &hi, &plo, &phi, &pseed, &pfresh, &poffset,
                        &pflags, &cap, &points, &unsafe, &inherited))
    return NULL;
  PyObject *result = NULL;
  float *x = NULL, *lo32 = NULL, *w32 = NULL;
  Py_ssize_t k, kp;
  if (d < 1 || check_boxes(&lo, &hi, d, &k) < 0 || check_boxes(&plo, &phi, d, &kp) < 0 ||
      check_seeds(&pseed, &pfresh, k, "parent_fresh") < 0)
    goto done;
  Py_ssize_t count = k ? unsafe.len / k : 0, m = k ? pflags.len / k : 0;
  if (k == 0 || kp != k || unsafe.len != k * count || points.len != k * count * d * (Py_ssize_t)sizeof(float) ||
      pflags.len != k * m || inherited.len != k * (Py_ssize_t)sizeof(int64_t) ||
      poffset.len != k * (Py_ssize_t)sizeof(int64_t) || cap < 0 || cap > count) {
    PyErr_SetString(PyExc_ValueError,
                    "parents (k, d), parent_flags (k, m), points (k, count, d), unsafe (k, count), inherited (k,) "
                    "must match, 0 <= cap <= count");
    goto done;
  }
  const int64_t *fresh = pfresh.buf, *offset = poffset.buf, *already = inherited.buf;
  for (Py_ssize_t b = 0; b < k; b++) {
    if (fresh[b] < 0 || offset[b] < 0 || offset[b] + fresh[b] > m) {
      PyErr_SetString(PyExc_ValueError, "parent_fresh, parent_offset: need 0 <= offset, fresh and offset + fresh <= m");
      goto done;
    }
    if (already[b] < 0 || already[b] > cap) {
      PyErr_SetString(PyExc_ValueError, "inherited: every entry must be in [0, cap] (the points already there)");
      goto done;
    }
  }
  x = aligned_alloc(64, sizeof(float) * (size_t)d * BLOCK);
  lo32 = malloc(sizeof(float) * (size_t)d), w32 = malloc(sizeof(float) * (size_t)d);
  if (!x || !lo32 || !w32) {
    PyErr_NoMemory();
    goto done;
  }
  Py_BEGIN_ALLOW_THREADS;
  for (Py_ssize_t b = 0; b < k; b++) {
    const double *cl = (const double *)lo.buf + b * d, *ch = (const double *)hi.buf + b * d;
    const double *pl = (const double *)plo.buf + b * d, *ph = (const double *)phi.buf + b * d;
    const uint8_t *labels = (const uint8_t *)pflags.buf + (size_t)b * m + offset[b];
    float *out = (float *)points.buf + (size_t)b * count * d;
    uint8_t *flags = (uint8_t *)unsafe.buf + (size_t)b * count;
    Py_ssize_t c = ((int64_t *)inherited.buf)[b];
    int cuts = 0, cut_dim[2 * MAX_CUTS];
    double cut_at[2 * MAX_CUTS];
    int cut_below[2 * MAX_CUTS]; /* 1: the child keeps p >= at; 0: p < at */
    for (int i = 0; i < d && cuts < 2 * MAX_CUTS; i++) {
      if (cl[i] != pl[i]) cut_dim[cuts] = i, cut_at[cuts] = cl[i], cut_below[cuts++] = 1;
      if (ch[i] != ph[i] && cuts < 2 * MAX_CUTS) cut_dim[cuts] = i, cut_at[cuts] = ch[i], cut_below[cuts++] = 0;
    }
    Rng rng;
    rng_seed(&rng, ((const uint64_t *)pseed.buf)[b]);
    box_floats(d, pl, ph, lo32, w32);
    for (Py_ssize_t s0 = 0; s0 < fresh[b] && c < cap; s0 += BLOCK) {
      fill_block(&rng, lo32, w32, d, x);
      for (int s = 0; s < BLOCK && s0 + s < fresh[b] && c < cap; s++) {
        int in = 1;
        for (int j = 0; j < cuts && in; j++) {
          double v = x[(size_t)cut_dim[j] * BLOCK + s];
          in = cut_below[j] ? v >= cut_at[j] : v < cut_at[j];
        }
        if (!in) continue;
        for (int i = 0; i < d; i++) out[(size_t)c * d + i] = x[(size_t)i * BLOCK + s];
        flags[c++] = labels[s0 + s];
      }
    }
    ((int64_t *)inherited.buf)[b] = c;
  }
  Py_END_ALLOW_THREADS;
  result = Py_NewRef(Py_None);
done:
  free(x), free(lo32), free(w32);
  RELEASE(&lo, &hi, &plo, &phi, &pseed, &pfresh, &poffset, &pflags, &points, &unsafe, &inherited);
  return result;
}

/* until(dims, params, cond, lo, hi, counts, seeds, want, keep, points, flags, drawn, agree):
 * draws up to counts[b] points in each box b, from its own seed, and stops at the first whose
 * label (unsafe: 1) is not want, but not before keep points are drawn; drawn[b] counts the points
 * drawn (counts[b] where none disagreed), agree[b] those that agreed; the first keep points and
 * labels go to points (k, keep, d) and flags (k, keep), for the split of a box that failed */
static PyObject *py_until(PyObject *self, PyObject *args) {
  Py_buffer dims, params, cond, lo, hi, counts, seeds, points, flags, drawn, agree;
  int want, keep;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*iiw*w*w*w*", &dims, &params, &cond, &lo, &hi, &counts, &seeds, &want,
                        &keep, &points, &flags, &drawn, &agree))
    return NULL;
  Work w = {0};
  PyObject *result = NULL;
  Py_ssize_t k;
  if (net_parse(&w.net, &dims, &params, &cond) < 0 || check_boxes(&lo, &hi, w.net.d, &k) < 0 ||
      check_seeds(&seeds, &counts, k, "counts") < 0)
    goto done;
  if (keep < 0 || points.len != k * keep * w.net.d * (Py_ssize_t)sizeof(float) || flags.len != k * keep ||
      drawn.len != k * (Py_ssize_t)sizeof(int64_t) || agree.len != k * (Py_ssize_t)sizeof(int64_t)) {
    PyErr_SetString(PyExc_ValueError,
                    "points (k, keep, d) float32, flags (k, keep) uint8, drawn and agree (k,) int64 must match");
    goto done;
  }
  const int64_t *count = counts.buf;
  for (Py_ssize_t b = 0; b < k; b++)
    if (count[b] < keep) {
      PyErr_SetString(PyExc_ValueError, "counts: every entry must be at least keep");
      goto done;
    }
  if (work_open(&w) < 0) goto done;
  Py_BEGIN_ALLOW_THREADS;
  for (Py_ssize_t b = 0; b < k; b++) {
    Rng rng;
    rng_seed(&rng, ((const uint64_t *)seeds.buf)[b]);
    box_start(&w, (const double *)lo.buf + b * w.net.d, (const double *)hi.buf + b * w.net.d);
    float *pts = (float *)points.buf + (size_t)b * keep * w.net.d;
    uint8_t *fl = (uint8_t *)flags.buf + (size_t)b * keep;
    int64_t n_drawn = 0, n_agree = 0;
    int stop = 0, dissent = 0;
    for (int64_t s0 = 0; s0 < count[b] && !stop; s0 += BLOCK) {
      int n = count[b] - s0 < BLOCK ? (int)(count[b] - s0) : BLOCK;
      int stored = s0 < keep ? (keep - s0 < n ? (int)(keep - s0) : n) : 0;
      sample_block(&w, &rng, stored ? pts + (size_t)s0 * w.net.d : NULL, stored);
      for (int s = 0; s < n && !stop; s++) {
        int label = w.g[s] > 0.0;
        if (s < stored) fl[s0 + s] = (uint8_t)label;
        n_drawn++;
        if (label == want)
          n_agree++;
        else
          dissent = 1;
        stop = dissent && n_drawn >= keep; /* the points kept are all drawn before it stops */
      }
    }
    ((int64_t *)drawn.buf)[b] = n_drawn;
    ((int64_t *)agree.buf)[b] = n_agree;
  }
  Py_END_ALLOW_THREADS;
  result = Py_NewRef(Py_None);
done:
  work_close(&w);
  RELEASE(&dims, &params, &cond, &lo, &hi, &counts, &seeds, &points, &flags, &drawn, &agree);
  return result;
}

/* margins(dims, params, cond, x, out): the margin of each row of x (n, d) float32 into out (n,)
 * float64 (the kernel the sampling uses, for the tests to hold against the torch network) */
static PyObject *py_margins(PyObject *self, PyObject *args) {
  Py_buffer dims, params, cond, x, out;
  if (!PyArg_ParseTuple(args, "y*y*y*y*w*", &dims, &params, &cond, &x, &out)) return NULL;
  Work w = {0};
  PyObject *result = NULL;
  if (net_parse(&w.net, &dims, &params, &cond) < 0) goto done;
  int d = w.net.d;
  Py_ssize_t n = x.len / ((Py_ssize_t)d * (Py_ssize_t)sizeof(float));
  if (x.len != n * d * (Py_ssize_t)sizeof(float) || out.len != n * (Py_ssize_t)sizeof(double)) {
    PyErr_SetString(PyExc_ValueError, "x (n, d) float32 and out (n,) float64 must match");
    goto done;
  }
  if (work_open(&w) < 0) goto done;
  const float *xs = x.buf;
  double *g = out.buf;
  for (Py_ssize_t s0 = 0; s0 < n; s0 += BLOCK) {
    Py_ssize_t m = n - s0 < BLOCK ? n - s0 : BLOCK;
    for (int s = 0; s < BLOCK; s++)
      for (int i = 0; i < d; i++) w.x[(size_t)i * BLOCK + s] = s < m ? xs[(size_t)(s0 + s) * d + i] : 0.0f;
    block_normalise(&w.net, w.x);
    block_margins(&w.net, w.x, w.buf0, w.buf1, w.g);
    for (Py_ssize_t s = 0; s < m; s++) g[s0 + s] = w.g[s];
  }
  result = Py_NewRef(Py_None);
done:
  work_close(&w);
  RELEASE(&dims, &params, &cond, &x, &out);
  return result;
}


/* the k-th smallest of v[0..n) (v reordered), Hoare's selection */
static double select_kth(double *v, Py_ssize_t n, Py_ssize_t k) {
  Py_ssize_t lo = 0, hi = n - 1;
  while (lo < hi) {
    double pivot = v[lo + (hi - lo) / 2];
    Py_ssize_t i = lo, j = hi;
    while (i <= j) {
      while (v[i] < pivot) i++;
      while (v[j] > pivot) j--;
      if (i <= j) {
        double t = v[i];
        v[i] = v[j], v[j] = t;
        i++, j--;
      }
    }
    if (k <= j)
      hi = j;
    else if (k >= i)
      lo = i;
    else
      return v[k];
  }
  return v[k];
}

/* per side of one box: the relative coordinates' sum over all samples and over the unsafe ones,
 * and the unsafe ones' least and greatest; returns how many are unsafe. The sums and extremes are
 * taken of the coordinates and moved into the box's units once (the extremes exactly: the map is
 * monotone; the sums to rounding, as numpy's own order of summation differs too). u: 4d scratch */
MULTIVERSION
static Py_ssize_t split_stats(const float *restrict p, const uint8_t *restrict un, Py_ssize_t n, int d,
                              const double *restrict lo, const double *restrict width, double *restrict umin,
                              double *restrict umax, double *restrict sum_u, double *restrict sum_all,
                              double *restrict u) {
  Py_ssize_t count = 0;
  double *all = u, *bad = u + d;
  float *least = (float *)(u + 2 * d), *most = (float *)(u + 3 * d);
  for (int i = 0; i < d; i++) all[i] = 0.0, bad[i] = 0.0, least[i] = INFINITY, most[i] = -INFINITY;
  for (Py_ssize_t s = 0; s < n; s++) {
    const float *ps = p + (size_t)s * d;
    for (int i = 0; i < d; i++) all[i] += ps[i];
    if (un[s]) {
      count++;
      for (int i = 0; i < d; i++) {
        bad[i] += ps[i];
        least[i] = ps[i] < least[i] ? ps[i] : least[i];
        most[i] = ps[i] > most[i] ? ps[i] : most[i];
      }
    }
  }
  for (int i = 0; i < d; i++) {
    double inv = 1.0 / (width[i] > 0 ? width[i] : 1.0);
    sum_all[i] = (all[i] - (double)n * lo[i]) * inv;
    sum_u[i] = (bad[i] - (double)count * lo[i]) * inv;
    umin[i] = count ? ((double)least[i] - lo[i]) * inv : INFINITY;
    umax[i] = count ? ((double)most[i] - lo[i]) * inv : -INFINITY;
  }
  return count;
}

/* split(d, lows, highs, points, unsafe, rows, out_lo, out_hi): the "distr" split of the boxes
 * rows (r,) of k, each from its n samples, the same rule and arithmetic order as
 * safety/enumeration.py's _split (its numpy reference): children (2r, d), the r left ones first */
static PyObject *py_split(PyObject *self, PyObject *args) {
  Py_buffer lows, highs, points, unsafe, rows, out_lo, out_hi;
  int d;
  if (!PyArg_ParseTuple(args, "iy*y*y*y*y*w*w*", &d, &lows, &highs, &points, &unsafe, &rows, &out_lo, &out_hi))
    return NULL;
  PyObject *result = NULL;
  double *scratch = NULL, *stats = NULL;
  Py_ssize_t k, r = rows.len / (Py_ssize_t)sizeof(int64_t);
  if (d < 1 || check_boxes(&lows, &highs, d, &k) < 0) goto done;
  Py_ssize_t n = k ? unsafe.len / k : 0;
  if (k == 0 || unsafe.len != k * n || points.len != k * n * d * (Py_ssize_t)sizeof(float) || n < 1 ||
      rows.len != r * (Py_ssize_t)sizeof(int64_t) || out_lo.len != 2 * r * d * (Py_ssize_t)sizeof(double) ||
      out_hi.len != out_lo.len) {
    PyErr_SetString(PyExc_ValueError,
                    "points (k, n, d) float32, unsafe (k, n) bool, rows (r,) int64, out (2r, d) float64 must match");
    goto done;
  }
  for (Py_ssize_t j = 0; j < r; j++)
    if (((const int64_t *)rows.buf)[j] < 0 || ((const int64_t *)rows.buf)[j] >= k) {
      PyErr_SetString(PyExc_ValueError, "rows: every entry must index one of the k boxes");
      goto done;
    }
  scratch = malloc(sizeof(double) * (size_t)(n > 4 * d ? n : 4 * d));
  stats = malloc(sizeof(double) * (size_t)d * 5);
  if (!scratch || !stats) {
    PyErr_NoMemory();
    goto done;
  }
  double *umin = stats, *umax = stats + d, *sum_u = stats + 2 * d, *sum_all = stats + 3 * d, *width = stats + 4 * d;
  for (Py_ssize_t j = 0; j < r; j++) {
    Py_ssize_t b = ((const int64_t *)rows.buf)[j];
    const double *lo = (const double *)lows.buf + b * d, *hi = (const double *)highs.buf + b * d;
    const float *p = (const float *)points.buf + (size_t)b * n * d;
    const uint8_t *un = (const uint8_t *)unsafe.buf + (size_t)b * n;
    for (int i = 0; i < d; i++) width[i] = hi[i] - lo[i];
    Py_ssize_t count = split_stats(p, un, n, d, lo, width, umin, umax, sum_u, sum_all, scratch);
    int dim_gap = 0, dim_sep = 0, dim_abs = 0;
    double best_gap = -INFINITY, best_sep = -INFINITY, best_width = -INFINITY;
    double n_unsafe = count > 1 ? (double)count : 1.0, n_safe = n - count > 1 ? (double)(n - count) : 1.0;
    for (int i = 0; i < d; i++) {
      int free = width[i] > 0;
      double gap_hi = free ? 1.0 - umax[i] : -1.0, gap_lo = free ? umin[i] : -1.0;
      double gap = gap_hi > gap_lo ? gap_hi : gap_lo;
      if (gap > best_gap) best_gap = gap, dim_gap = i;
      double sep = free ? fabs(sum_u[i] / n_unsafe - (sum_all[i] - sum_u[i]) / n_safe) : -1.0;
      if (sep > best_sep) best_sep = sep, dim_sep = i;
      double w = free ? width[i] : -1.0;
      if (w > best_width) best_width = w, dim_abs = i;
    }
    int dim;
    double cut;
    if (count == 0) { /* no unsafe sample: halve the widest side */
      dim = dim_abs, cut = 0.5;
    } else if (best_gap > 0.1) {
      double gap_hi = 1.0 - umax[dim_gap], gap_lo = umin[dim_gap];
      dim = dim_gap, cut = gap_hi >= gap_lo ? umax[dim_gap] : umin[dim_gap];
    } else {
      double noise = 3.0 * sqrt(1.0 / 12.0) * sqrt(1.0 / n_unsafe + 1.0 / n_safe);
      dim = best_sep > noise ? dim_sep : dim_abs;
      Py_ssize_t c = 0;
      for (Py_ssize_t s = 0; s < n; s++)
        if (un[s]) scratch[c++] = ((double)p[(size_t)s * d + dim] - lo[dim]) * (1.0 / (width[dim] > 0 ? width[dim] : 1.0));
      double below = select_kth(scratch, c, (c - 1) / 2), above = below;
      if (c % 2 == 0) { /* the least of the upper half */
        above = INFINITY;
        for (Py_ssize_t s = (c - 1) / 2 + 1; s < c; s++)
          if (scratch[s] < above) above = scratch[s];
      }
      cut = (below + above) / 2;
      cut = cut < 0.05 ? 0.05 : (cut > 0.95 ? 0.95 : cut);
    }
    double at = lo[dim] + cut * width[dim];
    double *left_lo = (double *)out_lo.buf + j * d, *left_hi = (double *)out_hi.buf + j * d;
    double *right_lo = (double *)out_lo.buf + (r + j) * d, *right_hi = (double *)out_hi.buf + (r + j) * d;
    memcpy(left_lo, lo, sizeof(double) * d), memcpy(left_hi, hi, sizeof(double) * d);
    memcpy(right_lo, lo, sizeof(double) * d), memcpy(right_hi, hi, sizeof(double) * d);
    left_hi[dim] = at, right_lo[dim] = at;
  }
  result = Py_NewRef(Py_None);
done:
  free(scratch), free(stats);
  RELEASE(&lows, &highs, &points, &unsafe, &rows, &out_lo, &out_hi);
  return result;
}

/* the AVX2 tanh where the CPU has it and on, else the generic one; whether it is the AVX2 one */
static int select_tanh(int on) {
  tanh_block = tanh_generic;
#if defined(__x86_64__) && defined(__GNUC__)
  if (on && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) tanh_block = tanh_avx2;
  return tanh_block == tanh_avx2;
#else
  return 0;
#endif
}

/* vector_path(on) -> whether the AVX2 tanh is in use after the call (the tests hold both paths
 * to float64: on=False selects the generic one) */
static PyObject *py_vector_path(PyObject *self, PyObject *args) {
  int on;
  if (!PyArg_ParseTuple(args, "p", &on)) return NULL;
  return PyBool_FromLong(select_tanh(on));
}

static PyMethodDef methods[] = {
    {"vector_path", py_vector_path, METH_VARARGS, "Choose the AVX2 tanh (where there is one) or the generic one."},
    {"draw", py_draw, METH_VARARGS, "Uniform points in boxes and whether each is unsafe."},
    {"inherit", py_inherit, METH_VARARGS, "A parent's points that lie in each child, drawn again from its seed."},
    {"until", py_until, METH_VARARGS, "Points in boxes until one's label is not the one wanted."},
    {"split", py_split, METH_VARARGS, "The distr split of boxes from their samples."},
    {"margins", py_margins, METH_VARARGS, "The property's margin at each input row."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_enumeration", NULL, -1, methods};

PyMODINIT_FUNC PyInit__enumeration(void) {
#if defined(__x86_64__) && defined(__GNUC__)
  __builtin_cpu_init();
#endif
  select_tanh(1);
  PyObject *m = PyModule_Create(&module);
  if (m && PyModule_AddIntConstant(m, "BLOCK", BLOCK) < 0) {
    Py_DECREF(m);
    return NULL;
  }
  return m;
}
