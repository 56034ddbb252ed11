/* The recovery check's paths (safety/recovery.py), in C.
 *
 * Every step the check rolls out a few dozen paths of the boat's closed-loop model for two
 * seconds and measures the hull's distance to every return along them. In numpy that is a few
 * hundred small array operations, whose call overhead doubled a filtered episode's time; here it
 * is one loop per path. RecoveryCheck(compiled=False) keeps the numpy reference (predict,
 * hull_distances, RecoveryCheck.margins) that the tests hold this to; the arithmetic is written
 * in the same order. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* the signed distance of point (px, py) to the hull rectangle at (x, y, c = cos, s = sin):
 * minus its depth inside (recovery.hull_distances with signed=True) */
static double signed_distance(double px, double py, double x, double y, double c, double s, double hx, double hy) {
  double rx = px - x, ry = py - y;
  double ax = fabs(c * rx + s * ry) - hx, ay = fabs(-s * rx + c * ry) - hy;
  if (ax > 0 || ay > 0) return hypot(fmax(ax, 0.0), fmax(ay, 0.0));
  return fmax(ax, ay);
}

/* the accelerations nearest (surge, yaw) that two thrusters give, each between low and high of
 * surge, `turn` of yaw per unit of their difference (recovery._allocate) */
static void allocate(double surge, double yaw, double low, double high, double turn, double *du, double *dr) {
  double left = 0.5 * (surge - yaw / turn), right = 0.5 * (surge + yaw / turn);
  if (left >= low && left <= high && right >= low && right <= high) {
    *du = surge, *dr = yaw;
    return;
  }
  double t2 = turn * turn, best = INFINITY, out_l = left, out_r = right;
  for (int e = 0; e < 2; e++) {
    double fixed = e == 0 ? low : high;
    double r = clip((surge - fixed + t2 * fixed + turn * yaw) / (1.0 + t2), low, high);
    double lf = clip((surge - fixed + t2 * fixed - turn * yaw) / (1.0 + t2), low, high);
    double cand[2][2] = {{fixed, r}, {lf, fixed}};
    for (int j = 0; j < 2; j++) {
      double cl = cand[j][0], cr = cand[j][1];
      double cost = (cl + cr - surge) * (cl + cr - surge) + (turn * (cr - cl) - yaw) * (turn * (cr - cl) - yaw);
      if (cost < best) best = cost, out_l = cl, out_r = cr;
    }
  }
  *du = out_l + out_r, *dr = turn * (out_r - out_l);
}

/* margins(params, pose, velocity, first, then, points, required, margins_out, shortfall_out)
 * params: tau_v, tau_omega, accel, brake, yaw_accel, sway_drag, dt, substeps, steps, hx, hy, coupled,
 *   gx, gy (the disturbance: a world-frame acceleration driving the sway), memory (its fading, s),
 *   cx, cy (the water current, world frame: the model runs through the water, the water carries the boat)
 * pose (x, y, yaw), velocity (u, w, r); first, then: (B, 2); points (N, 2); required (steps + 2) */
static PyObject *py_margins(PyObject *self, PyObject *args) {
  Py_buffer params, pose, velocity, first, then, points, required, margins, shortfall;
  if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*w*w*", &params, &pose, &velocity, &first, &then, &points, &required,
                        &margins, &shortfall))
    return NULL;
  PyObject *result = NULL;
  const double *q = params.buf;
  Py_ssize_t count = first.len / (Py_ssize_t)(2 * sizeof(double));
  Py_ssize_t n = points.len / (Py_ssize_t)(2 * sizeof(double));
  int substeps = (int)q[7], steps = (int)q[8];
  if (params.len < (Py_ssize_t)(17 * sizeof(double)) || pose.len < (Py_ssize_t)(3 * sizeof(double)) ||
      velocity.len < (Py_ssize_t)(3 * sizeof(double)) || then.len != first.len ||
      required.len < (Py_ssize_t)((steps + 2) * sizeof(double)) ||
      margins.len < (Py_ssize_t)(count * sizeof(double)) || shortfall.len < (Py_ssize_t)(count * sizeof(double))) {
    PyErr_SetString(PyExc_ValueError, "_recovery.margins: buffers of the wrong size");
    goto done;
  }
  const double tau_v = q[0], tau_w = q[1], accel = q[2], brake = q[3], yaw_accel = q[4], k = q[5];
  const double h = q[6] / substeps, hx = q[9], hy = q[10];
  const int coupled = q[11] != 0.0;
  const double gx = q[12], gy = q[13], memory = q[14], cx = q[15], cy = q[16];
  const int disturbed = gx != 0.0 || gy != 0.0;
  const double low = -0.5 * brake, high = 0.5 * accel, turn = yaw_accel / (high - low);
  const double *p0 = pose.buf, *v0 = velocity.buf, *f = first.buf, *t = then.buf, *pts = points.buf;
  const double *req = required.buf;
  double *out_margin = margins.buf, *out_short = shortfall.buf;
  /* a path that starts inside the clearance has only to come no nearer (the start is every path's) */
  double start = INFINITY;
  {
    double c = cos(p0[2]), s = sin(p0[2]);
    for (Py_ssize_t i = 0; i < n; i++) {
      double d = signed_distance(pts[2 * i], pts[2 * i + 1], p0[0], p0[1], c, s, hx, hy);
      if (d < start) start = d;
    }
  }
  double allowance = fmin(start - req[0], 0.0);
  for (Py_ssize_t b = 0; b < count; b++) {
    double x = p0[0], y = p0[1], psi = p0[2], r = v0[2];
    double u = v0[0] - (cos(psi) * cx + sin(psi) * cy), w = v0[1] - (-sin(psi) * cx + cos(psi) * cy);
    double least = INFINITY, lack = 0.0, deepest = INFINITY;
    int touched = 0;
    for (int step = 0; step <= steps; step++) {
      const double *ref = step == 0 ? f + 2 * b : t + 2 * b;
      for (int sub = 0; sub < substeps; sub++) {
        double du, dr;
        if (coupled)
          allocate((ref[0] - u) / tau_v, (ref[1] - r) / tau_w, low, high, turn, &du, &dr);
        else
          du = clip((ref[0] - u) / tau_v, -brake, accel), dr = clip((ref[1] - r) / tau_w, -yaw_accel, yaw_accel);
        double c = cos(psi), s = sin(psi);
        double dw = -k * w * fabs(w) - u * r;
        if (disturbed) dw = dw + exp(-(step * substeps + sub) * h / memory) * (-s * gx + c * gy);
        x = x + h * (c * u - s * w + cx);
        y = y + h * (s * u + c * w + cy);
        psi = psi + h * r;
        u = u + h * du, w = w + h * dw, r = r + h * dr;
      }
      double c = cos(psi), s = sin(psi), closest = INFINITY;
      for (Py_ssize_t i = 0; i < n; i++) {
        double d = signed_distance(pts[2 * i], pts[2 * i + 1], x, y, c, s, hx, hy);
        if (d < closest) closest = d;
      }
      double need = req[step + 1] + allowance;
      if (closest - need < least) least = closest - need;
      if (closest < deepest) deepest = closest;
      if (start > 0.0 && closest <= 0.0) touched = 1; /* contact ends a path: it keeps the deepest it reached */
      double missing = need - (touched ? deepest : closest);
      if (missing > 0.0) lack += missing;
    }
    out_margin[b] = least;
    out_short[b] = lack;
  }
  result = Py_None;
  Py_INCREF(result);
done:
  PyBuffer_Release(&params), PyBuffer_Release(&pose), PyBuffer_Release(&velocity);
  PyBuffer_Release(&first), PyBuffer_Release(&then), PyBuffer_Release(&points);
  PyBuffer_Release(&required), PyBuffer_Release(&margins), PyBuffer_Release(&shortfall);
  return result;
}

static PyMethodDef methods[] = {
    {"margins", py_margins, METH_VARARGS, "Each path's least margin and its shortfall (safety/recovery.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_recovery", "The recovery check's paths, in C.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__recovery(void) { return PyModule_Create(&module); }
