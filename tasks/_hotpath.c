/* Per-control-step arithmetic of the navigation task, in C.
 *
 * Each function takes contiguous float64/int32/uint8 buffers (numpy arrays) and mirrors a
 * numpy reference implementation kept in Python (tasks/lidar.py, tasks/geometry.py,
 * tasks/navigation.py); tests/test_hotpath.py checks that the two agree. The point is the
 * call count, not the arithmetic: a handful of numpy calls on 17 or 60 numbers cost ~1 us each,
 * which is most of what env.step spends outside MuJoCo. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

static int check_size(Py_buffer *b, Py_ssize_t bytes, const char *what) {
  if (b->len != bytes) {
    PyErr_Format(PyExc_ValueError, "%s: expected %zd bytes, got %zd", what, bytes, b->len);
    return 0;
  }
  return 1;
}

/* lidar_reduce(raw, noise or None, rays, range_min, range_max, mean_out, min_out[, rays_out])
 * no-hit (-1) -> range_max, add noise, clip, then mean and min per sector; rays_out (optional)
 * receives every ray's reading after the same processing. */
static PyObject *lidar_reduce(PyObject *self, PyObject *args) {
  Py_buffer raw, mean, low, noise = {0}, each = {0};
  PyObject *noise_obj, *each_obj = Py_None;
  int rays;
  double rmin, rmax;
  if (!PyArg_ParseTuple(args, "y*Oiddw*w*|O", &raw, &noise_obj, &rays, &rmin, &rmax, &mean, &low, &each_obj))
    return NULL;
  PyObject *result = NULL;
  Py_ssize_t n = raw.len / (Py_ssize_t)sizeof(double);
  int has_noise = noise_obj != Py_None, has_each = 0;
  if (has_noise && PyObject_GetBuffer(noise_obj, &noise, PyBUF_SIMPLE) < 0) goto done_nonoise;
  if (each_obj != Py_None) {
    if (PyObject_GetBuffer(each_obj, &each, PyBUF_WRITABLE) < 0) goto done;
    has_each = 1;
  }
  if (rays < 1 || n % rays) {
    PyErr_SetString(PyExc_ValueError, "lidar_reduce: ray count does not divide the readings");
    goto done;
  }
  Py_ssize_t sectors = n / rays;
  if (!check_size(&mean, sectors * (Py_ssize_t)sizeof(double), "mean_out") ||
      !check_size(&low, sectors * (Py_ssize_t)sizeof(double), "min_out") ||
      (has_noise && !check_size(&noise, raw.len, "noise")) || (has_each && !check_size(&each, raw.len, "rays_out")))
    goto done;
  const double *r = (const double *)raw.buf, *z = has_noise ? (const double *)noise.buf : NULL;
  double *mo = (double *)mean.buf, *lo = (double *)low.buf, *eo = has_each ? (double *)each.buf : NULL;
  for (Py_ssize_t s = 0; s < sectors; s++) {
    double sum = 0.0, m = INFINITY;
    for (int k = 0; k < rays; k++) {
      Py_ssize_t i = s * rays + k;
      double v = r[i] < 0.0 ? rmax : r[i];
      if (z) v += z[i];
      v = v < rmin ? rmin : (v > rmax ? rmax : v);
      if (eo) eo[i] = v;
      sum += v;
      if (v < m) m = v;
    }
    mo[s] = sum * (1.0 / rays);
    lo[s] = m;
  }
  result = Py_NewRef(Py_None);
done:
  if (has_each) PyBuffer_Release(&each);
  if (has_noise) PyBuffer_Release(&noise);
done_nonoise:
  PyBuffer_Release(&raw);
  PyBuffer_Release(&mean);
  PyBuffer_Release(&low);
  return result;
}

/* footprint_distance(x, y, packed) -> signed distance to the nearest rounded rectangle;
 * packed rows: centre x, centre y, axis cos, axis sin, half x, half y, radius. */
static PyObject *footprint_distance(PyObject *self, PyObject *args) {
  double x, y;
  Py_buffer packed;
  if (!PyArg_ParseTuple(args, "ddy*", &x, &y, &packed)) return NULL;
  Py_ssize_t k = packed.len / (Py_ssize_t)(7 * sizeof(double));
  const double *f = (const double *)packed.buf;
  double best = INFINITY;
  for (Py_ssize_t i = 0; i < k; i++, f += 7) {
    double dx = x - f[0], dy = y - f[1];
    double qx = fabs(dx * f[2] + dy * f[3]) - f[4];
    double qy = fabs(dy * f[2] - dx * f[3]) - f[5];
    double inside = fmin(fmax(qx, qy), 0.0);
    double outside = hypot(fmax(qx, 0.0), fmax(qy, 0.0));
    double dist = outside + inside - f[6];
    if (dist < best) best = dist;
  }
  PyBuffer_Release(&packed);
  return PyFloat_FromDouble(best);
}

/* distance from (px, py) to the rectangle centred at (cx, cy) with axes (ux, uy), (-uy, ux),
 * half-extents hx, hy (0 inside) */
static double rect_point(double px, double py, double cx, double cy, double ux, double uy, double hx, double hy) {
  double dx = px - cx, dy = py - cy;
  double qx = fabs(dx * ux + dy * uy) - hx, qy = fabs(dy * ux - dx * uy) - hy;
  return hypot(fmax(qx, 0.0), fmax(qy, 0.0));
}

/* footprint_rect_distance(x, y, yaw, hx, hy, packed) -> signed distance from the rectangle
 * (x, y, yaw, half-extents hx, hy) to the nearest rounded rectangle of packed (footprint_distance's
 * rows): apart, the nearest of the corners of each to the other (the nearest points of two convex
 * polygons include a corner); overlapping (no separating edge normal), the least depth along an
 * edge normal; less each footprint's radius. */
static PyObject *footprint_rect_distance(PyObject *self, PyObject *args) {
  double x, y, yaw, hx, hy;
  Py_buffer packed;
  if (!PyArg_ParseTuple(args, "dddddy*", &x, &y, &yaw, &hx, &hy, &packed)) return NULL;
  Py_ssize_t k = packed.len / (Py_ssize_t)(7 * sizeof(double));
  const double *f = (const double *)packed.buf;
  const double ux = cos(yaw), uy = sin(yaw);
  const double sx[4] = {-1.0, -1.0, 1.0, 1.0}, sy[4] = {-1.0, 1.0, -1.0, 1.0};
  double best = INFINITY;
  for (Py_ssize_t i = 0; i < k; i++, f += 7) {
    const double ax = f[2], ay = f[3], fx = f[4], fy = f[5];
    const double gx = f[0] - x, gy = f[1] - y;
    const double normals[4][2] = {{ux, uy}, {-uy, ux}, {ax, ay}, {-ay, ax}};
    double separation = -INFINITY;
    for (int j = 0; j < 4; j++) {
      double nx = normals[j][0], ny = normals[j][1];
      double s = fabs(gx * nx + gy * ny) - hx * fabs(ux * nx + uy * ny) - hy * fabs(-uy * nx + ux * ny) -
                 fx * fabs(ax * nx + ay * ny) - fy * fabs(-ay * nx + ax * ny);
      if (s > separation) separation = s;
    }
    double dist = separation;
    if (separation > 0.0) {
      dist = INFINITY;
      for (int c = 0; c < 4; c++) {
        /* a corner of the robot's rectangle against the footprint's, and the other way round */
        double mx = x + sx[c] * hx * ux - sy[c] * hy * uy, my = y + sx[c] * hx * uy + sy[c] * hy * ux;
        double tx = f[0] + sx[c] * fx * ax - sy[c] * fy * ay, ty = f[1] + sx[c] * fx * ay + sy[c] * fy * ax;
        dist = fmin(dist, rect_point(mx, my, f[0], f[1], ax, ay, fx, fy));
        dist = fmin(dist, rect_point(tx, ty, x, y, ux, uy, hx, hy));
      }
    }
    dist -= f[6];
    if (dist < best) best = dist;
  }
  PyBuffer_Release(&packed);
  return PyFloat_FromDouble(best);
}

/* any_pair(geom, dist, table, ngeom) -> whether some contact i with dist[i] <= 0 has
 * table[geom[2i] * ngeom + geom[2i+1]] set. */
static PyObject *any_pair(PyObject *self, PyObject *args) {
  Py_buffer geom, dist, table;
  int ngeom;
  if (!PyArg_ParseTuple(args, "y*y*y*i", &geom, &dist, &table, &ngeom)) return NULL;
  PyObject *result = NULL;
  Py_ssize_t ncon = dist.len / (Py_ssize_t)sizeof(double);
  if (!check_size(&geom, ncon * 2 * (Py_ssize_t)sizeof(int32_t), "geom") ||
      !check_size(&table, (Py_ssize_t)ngeom * ngeom, "table"))
    goto done;
  const int32_t *g = (const int32_t *)geom.buf;
  const double *dd = (const double *)dist.buf;
  const uint8_t *t = (const uint8_t *)table.buf;
  int hit = 0;
  for (Py_ssize_t i = 0; i < ncon && !hit; i++) {
    int32_t a = g[2 * i], b = g[2 * i + 1];
    if (a < 0 || b < 0 || a >= ngeom || b >= ngeom) continue; /* flex/unknown: not ours */
    hit = dd[i] <= 0.0 && t[(Py_ssize_t)a * ngeom + b];
  }
  result = PyBool_FromLong(hit);
done:
  PyBuffer_Release(&geom);
  PyBuffer_Release(&dist);
  PyBuffer_Release(&table);
  return result;
}

static PyMethodDef methods[] = {
    {"lidar_reduce", lidar_reduce, METH_VARARGS, "Per-sector mean and min of lidar rays (in place)."},
    {"footprint_distance", footprint_distance, METH_VARARGS, "Signed distance to the nearest footprint."},
    {"footprint_rect_distance", footprint_rect_distance, METH_VARARGS,
     "Signed distance from a rectangle to the nearest footprint."},
    {"any_pair", any_pair, METH_VARARGS, "Whether a penetrating contact joins a flagged geom pair."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "tasks._hotpath", NULL, -1, methods};

PyMODINIT_FUNC PyInit__hotpath(void) { return PyModule_Create(&module); }
