/* The aquatic drone's NMPC, solved in C: condensed Gauss-Newton SQP with a box-constrained QP.
 *
 * The problem is safety/nmpc.py's, unchanged: over `horizon` control steps of `dt`, choose the
 * thrust commands U = (u_0 .. u_{H-1}) within [tmin, tmax] that minimise
 *
 *   sum_k  w_v (v1_{k+1} - v_ref)^2 + w_r (omega3_{k+1} - omega_ref)^2
 *        + w_t |u_k / tmax|^2 + w_d |(u_k - u_{k-1}) / tmax|^2,        u_{-1} = previous command,
 *
 * with x_{k+1} = F(x_k, u_k) (`substeps` RK4 steps of the still-water planar model). Here the
 * states are eliminated (single shooting: the same optimum as the casadi statement's multiple
 * shooting, with 2H unknowns instead of 8H+6), so every problem is a bound-constrained nonlinear
 * least-squares problem. Each Gauss-Newton iteration linearises the rollout (sensitivities
 * dx_k/du_j propagated with the generated Jacobians A_k, B_k), solves the box-constrained QP by a
 * primal active-set method on a dense Cholesky factor, and backtracks on the cost (Armijo).
 * A fixed point of the iteration satisfies the problem's first-order (KKT) conditions, so a
 * converged solution is the casadi solvers' solution up to their tolerances.
 *
 * F, A and B come from casadi's code generator (safety/_nmpc_model.c, see safety/nmpc_codegen.py).
 * Everything runs with the GIL held on static buffers: one solve at a time per process. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "_nmpc_model.c"

#define NX 6
#define NU 2
#define NTHETA 10
#define MAX_H 100
#define MAX_N (NU * MAX_H)
#define WORK_W 4096
#define WORK_IW 64
#define WORK_ARG 16

enum { OK = 0, MAX_ITER = 1, LINE_SEARCH = 2, QP_FAILED = 3, NOT_FINITE = 4 };

static casadi_real work_w[WORK_W];
static casadi_int work_iw[WORK_IW];

typedef struct {
  int horizon, substeps;
  double h;  /* dt / substeps */
  const double *theta, *x0, *uprev;
  double vref, wref, wv, wr, tw, rw, tmin, tmax;
} Problem;

/* scratch of the linearisation and the QP (static: sizes bounded by MAX_H) */
static double S[NX][MAX_N];      /* dx_k / dU at the current k */
static double J[2 * MAX_H][MAX_N]; /* tracking rows of the residual Jacobian */
static double M[MAX_N][MAX_N];   /* Gauss-Newton Hessian J^T J */
static double G[MAX_N];          /* J^T r */
static double L[MAX_N * MAX_N];  /* Cholesky factor of the free block */

/* one RK4 step of h; A (column-major 6x6) and B (6x2) when asked */
static int rk4_step(const Problem *p, const double *x, const double *u, double *xn, double *A, double *B) {
  const casadi_real *arg[WORK_ARG] = {x, u, p->theta, &p->h};
  casadi_real *res[WORK_ARG] = {xn, A, B};
  return A ? safenav_boat_step_jac(arg, res, work_iw, work_w, 0) : safenav_boat_step(arg, res, work_iw, work_w, 0);
}

/* x_next = F(x, u) over dt by `substeps` steps; with A, B the chain rule across substeps */
static int control_step(const Problem *p, const double *x, const double *u, double *xn, double *A, double *B) {
  double cur[NX], nxt[NX], As[NX * NX], Bs[NX * NU], tmpA[NX * NX], tmpB[NX * NU];
  memcpy(cur, x, sizeof cur);
  if (A) {
    memset(A, 0, sizeof(double) * NX * NX);
    memset(B, 0, sizeof(double) * NX * NU);
    for (int i = 0; i < NX; i++) A[i + NX * i] = 1.0;
  }
  for (int s = 0; s < p->substeps; s++) {
    if (rk4_step(p, cur, u, nxt, A ? As : NULL, A ? Bs : NULL)) return -1;
    if (A) { /* A <- As A, B <- As B + Bs (column-major) */
      for (int j = 0; j < NX; j++)
        for (int i = 0; i < NX; i++) {
          double acc = 0.0;
          for (int k = 0; k < NX; k++) acc += As[i + NX * k] * A[k + NX * j];
          tmpA[i + NX * j] = acc;
        }
      for (int j = 0; j < NU; j++)
        for (int i = 0; i < NX; i++) {
          double acc = Bs[i + NX * j];
          for (int k = 0; k < NX; k++) acc += As[i + NX * k] * B[k + NX * j];
          tmpB[i + NX * j] = acc;
        }
      memcpy(A, tmpA, sizeof tmpA);
      memcpy(B, tmpB, sizeof tmpB);
    }
    memcpy(cur, nxt, sizeof cur);
  }
  memcpy(xn, cur, sizeof cur);
  return 0;
}

static double regularisation(const Problem *p, const double *U) {
  double f = 0.0, inv = 1.0 / p->tmax;
  for (int k = 0; k < p->horizon; k++)
    for (int i = 0; i < NU; i++) {
      double t = U[NU * k + i] * inv;
      double prev = k ? U[NU * (k - 1) + i] : p->uprev[i];
      double d = (U[NU * k + i] - prev) * inv;
      f += p->tw * t * t + p->rw * d * d;
    }
  return f;
}

/* the cost at U (a rollout, no derivatives); NAN when the rollout fails */
static double cost(const Problem *p, const double *U) {
  double x[NX], xn[NX], f = 0.0;
  memcpy(x, p->x0, sizeof x);
  for (int k = 0; k < p->horizon; k++) {
    if (control_step(p, x, U + NU * k, xn, NULL, NULL)) return NAN;
    double ev = xn[3] - p->vref, er = xn[5] - p->wref;
    f += p->wv * ev * ev + p->wr * er * er;
    memcpy(x, xn, sizeof x);
  }
  f += regularisation(p, U);
  return isfinite(f) ? f : NAN;
}

/* cost, G = J^T r and M = J^T J at U; returns the cost (NAN on failure) */
static double linearise(const Problem *p, const double *U) {
  const int H = p->horizon, n = NU * H;
  double x[NX], xn[NX], A[NX * NX], B[NX * NU], col[NX], f = 0.0;
  double sv = sqrt(p->wv), sr = sqrt(p->wr);
  memcpy(x, p->x0, sizeof x);
  for (int i = 0; i < n; i++) {
    G[i] = 0.0;
    for (int j = 0; j < n; j++) M[i][j] = 0.0;
  }
  for (int k = 0; k < H; k++) {
    if (control_step(p, x, U + NU * k, xn, A, B)) return NAN;
    const int m = NU * k; /* columns of earlier inputs: S <- A S */
    for (int c = 0; c < m; c++) {
      for (int i = 0; i < NX; i++) {
        double acc = 0.0;
        for (int j = 0; j < NX; j++) acc += A[i + NX * j] * S[j][c];
        col[i] = acc;
      }
      for (int i = 0; i < NX; i++) S[i][c] = col[i];
    }
    for (int c = 0; c < NU; c++)
      for (int i = 0; i < NX; i++) S[i][m + c] = B[i + NX * c];
    const int w = m + NU; /* nonzero width of this step's rows */
    double rv = sv * (xn[3] - p->vref), rr = sr * (xn[5] - p->wref);
    f += rv * rv + rr * rr;
    double *jv = J[2 * k], *jr = J[2 * k + 1];
    for (int c = 0; c < w; c++) {
      jv[c] = sv * S[3][c];
      jr[c] = sr * S[5][c];
      G[c] += rv * jv[c] + rr * jr[c];
    }
    for (int a = 0; a < w; a++) {
      double va = jv[a], ra = jr[a];
      for (int b = 0; b <= a; b++) M[a][b] += va * jv[b] + ra * jr[b];
    }
    memcpy(x, xn, sizeof x);
  }
  /* the regularisation's rows: w_t |u / tmax|^2 and w_d |(u_k - u_{k-1}) / tmax|^2 */
  const double ct = p->tw / (p->tmax * p->tmax), cd = p->rw / (p->tmax * p->tmax);
  for (int k = 0; k < H; k++)
    for (int i = 0; i < NU; i++) {
      int a = NU * k + i;
      double prev = k ? U[a - NU] : p->uprev[i];
      double d = U[a] - prev;
      G[a] += ct * U[a] + cd * d;
      M[a][a] += ct + cd;
      if (k) {
        G[a - NU] -= cd * d;
        M[a - NU][a - NU] += cd;
        M[a][a - NU] -= cd;
      }
    }
  for (int a = 0; a < n; a++)
    for (int b = a + 1; b < n; b++) M[a][b] = M[b][a];
  f += regularisation(p, U);
  for (int a = 0; a < n; a++)
    if (!isfinite(G[a])) return NAN;
  return isfinite(f) ? f : NAN;
}

/* Cholesky of M restricted to idx[0..m), in L (row-major m x m); 0 on success */
static int cholesky(const int *idx, int m) {
  for (int i = 0; i < m; i++)
    for (int j = 0; j <= i; j++) {
      double s = M[idx[i]][idx[j]];
      for (int k = 0; k < j; k++) s -= L[i * m + k] * L[j * m + k];
      if (i == j) {
        if (!(s > 0.0)) return -1;
        L[i * m + i] = sqrt(s);
      } else {
        L[i * m + j] = s / L[j * m + j];
      }
    }
  return 0;
}

static void cholesky_solve(int m, double *b) {
  for (int i = 0; i < m; i++) {
    double s = b[i];
    for (int k = 0; k < i; k++) s -= L[i * m + k] * b[k];
    b[i] = s / L[i * m + i];
  }
  for (int i = m - 1; i >= 0; i--) {
    double s = b[i];
    for (int k = i + 1; k < m; k++) s -= L[k * m + i] * b[k];
    b[i] = s / L[i * m + i];
  }
}

/* min 1/2 d'Md + G'd  s.t. lo <= d <= hi (lo <= 0 <= hi): primal active set from d = 0 */
static int box_qp(int n, const double *lo, const double *hi, double *d) {
  enum { FREE = 0, LOWER = 1, UPPER = 2 };
  int state[MAX_N], idx[MAX_N];
  double rhs[MAX_N];
  for (int i = 0; i < n; i++) {
    d[i] = 0.0;
    state[i] = FREE;
    if (lo[i] >= 0.0 && G[i] > 0.0) state[i] = LOWER, d[i] = lo[i];
    if (hi[i] <= 0.0 && G[i] < 0.0) state[i] = UPPER, d[i] = hi[i];
  }
  for (int iter = 0; iter < 4 * n + 20; iter++) {
    int m = 0;
    for (int i = 0; i < n; i++)
      if (state[i] == FREE) idx[m++] = i;
    if (m && cholesky(idx, m)) return -1;
    for (int a = 0; a < m; a++) { /* the free block's minimiser with the bounded ones held */
      double s = -G[idx[a]];
      for (int j = 0; j < n; j++)
        if (state[j] != FREE) s -= M[idx[a]][j] * d[j];
      rhs[a] = s;
    }
    if (m) cholesky_solve(m, rhs);
    double alpha = 1.0;
    int block = -1, block_lower = 0;
    for (int a = 0; a < m; a++) {
      int i = idx[a];
      double s = rhs[a] - d[i];
      if (s < 0.0 && d[i] + s < lo[i]) {
        double t = (lo[i] - d[i]) / s;
        if (t < alpha) alpha = t, block = i, block_lower = 1;
      } else if (s > 0.0 && d[i] + s > hi[i]) {
        double t = (hi[i] - d[i]) / s;
        if (t < alpha) alpha = t, block = i, block_lower = 0;
      }
    }
    for (int a = 0; a < m; a++) d[idx[a]] += alpha * (rhs[a] - d[idx[a]]);
    if (block >= 0) { /* a bound stopped the step: it joins the working set */
      state[block] = block_lower ? LOWER : UPPER;
      d[block] = block_lower ? lo[block] : hi[block];
      continue;
    }
    /* at the working set's minimiser: release the bound whose multiplier has the wrong sign */
    int worst = -1;
    double worst_value = 0.0;
    for (int i = 0; i < n; i++) {
      if (state[i] == FREE) continue;
      double g = G[i];
      for (int j = 0; j < n; j++) g += M[i][j] * d[j];
      double wrong = state[i] == LOWER ? -g : g; /* > 0: the cost falls moving inside */
      if (wrong > worst_value) worst_value = wrong, worst = i;
    }
    if (worst < 0) return 0;
    state[worst] = FREE;
  }
  return -1;
}

/* Gauss-Newton with backtracking from U (in place); *iterations and *f_out set */
static int gauss_newton(const Problem *p, double *U, double tol, int max_iter, int *iterations, double *f_out) {
  const int n = NU * p->horizon;
  double d[MAX_N], lo[MAX_N], hi[MAX_N], trial[MAX_N];
  for (int i = 0; i < n; i++) U[i] = U[i] < p->tmin ? p->tmin : (U[i] > p->tmax ? p->tmax : U[i]);
  *iterations = 0;
  *f_out = NAN;
  for (int it = 0; it < max_iter; it++) {
    double f = linearise(p, U);
    *f_out = f;
    if (isnan(f)) return NOT_FINITE;
    for (int i = 0; i < n; i++) lo[i] = p->tmin - U[i], hi[i] = p->tmax - U[i];
    if (box_qp(n, lo, hi, d)) return QP_FAILED;
    double slope = 0.0, step = 0.0;
    for (int i = 0; i < n; i++) {
      slope += G[i] * d[i];
      step = fmax(step, fabs(d[i]));
    }
    *iterations = it + 1;
    if (step <= tol) { /* the QP leaves U where it is: a KKT point */
      for (int i = 0; i < n; i++) U[i] += d[i];
      *f_out = cost(p, U);
      return isnan(*f_out) ? NOT_FINITE : OK;
    }
    double alpha = 1.0, ft = NAN;
    for (; alpha > 1e-10; alpha *= 0.5) {
      for (int i = 0; i < n; i++) {
        double v = U[i] + alpha * d[i];
        trial[i] = v < p->tmin ? p->tmin : (v > p->tmax ? p->tmax : v);
      }
      ft = cost(p, trial);
      /* f = |r|^2 falls at 2 G'd per unit step; Armijo with c = 1e-4 */
      if (!isnan(ft) && ft <= f + 2e-4 * alpha * slope) break;
    }
    if (!(alpha > 1e-10)) return LINE_SEARCH;
    memcpy(U, trial, sizeof(double) * n);
    *f_out = ft;
    if (alpha * step <= tol) return OK;
  }
  return MAX_ITER;
}

static int check_len(Py_buffer *b, Py_ssize_t count, const char *what) {
  if (b->len != count * (Py_ssize_t)sizeof(double)) {
    PyErr_Format(PyExc_ValueError, "%s: expected %zd float64 values, got %zd bytes", what, count, b->len);
    return 0;
  }
  return 1;
}

/* solve(x0[6], uprev[2], U[2H] (in/out), theta[10], v_ref, omega_ref, dt, substeps,
 *       w_v, w_r, w_t, w_d, tmin, tmax, tol, max_iter) -> (status, iterations, cost) */
static PyObject *py_solve(PyObject *self, PyObject *args) {
  Py_buffer x0, uprev, U, theta;
  Problem p;
  double dt, tol;
  int max_iter;
  if (!PyArg_ParseTuple(args, "y*y*w*y*dddidddddddi", &x0, &uprev, &U, &theta, &p.vref, &p.wref, &dt,
                        &p.substeps, &p.wv, &p.wr, &p.tw, &p.rw, &p.tmin, &p.tmax, &tol, &max_iter))
    return NULL;
  PyObject *result = NULL;
  Py_ssize_t n = U.len / (Py_ssize_t)sizeof(double);
  p.horizon = (int)(n / NU);
  if (!check_len(&x0, NX, "x0") || !check_len(&uprev, NU, "uprev") || !check_len(&theta, NTHETA, "theta"))
    goto done;
  if (n % NU || p.horizon < 1 || p.horizon > MAX_H) {
    PyErr_Format(PyExc_ValueError, "U: expected 2 x horizon float64 values with 1 <= horizon <= %d", MAX_H);
    goto done;
  }
  if (p.substeps < 1 || !(dt > 0.0) || !(p.tmax > p.tmin) || max_iter < 1) {
    PyErr_SetString(PyExc_ValueError, "solve: need substeps >= 1, dt > 0, tmax > tmin, max_iter >= 1");
    goto done;
  }
  p.h = dt / p.substeps;
  p.x0 = (const double *)x0.buf;
  p.uprev = (const double *)uprev.buf;
  p.theta = (const double *)theta.buf;
  int iterations, status;
  double f;
  int finite = isfinite(p.vref) && isfinite(p.wref);
  for (int i = 0; i < NX; i++) finite = finite && isfinite(p.x0[i]);
  if (finite) {
    status = gauss_newton(&p, (double *)U.buf, tol, max_iter, &iterations, &f);
  } else {
    status = NOT_FINITE, iterations = 0, f = NAN;
  }
  result = Py_BuildValue("iid", status, iterations, f);
done:
  PyBuffer_Release(&x0);
  PyBuffer_Release(&uprev);
  PyBuffer_Release(&U);
  PyBuffer_Release(&theta);
  return result;
}

/* step(x[6], u[2], theta[10], dt, substeps, x_next_out[6], A_out[36], B_out[12]): column-major A, B */
static PyObject *py_step(PyObject *self, PyObject *args) {
  Py_buffer x, u, theta, xn, A, B;
  Problem p;
  double dt;
  if (!PyArg_ParseTuple(args, "y*y*y*diw*w*w*", &x, &u, &theta, &dt, &p.substeps, &xn, &A, &B)) return NULL;
  PyObject *result = NULL;
  if (!check_len(&x, NX, "x") || !check_len(&u, NU, "u") || !check_len(&theta, NTHETA, "theta") ||
      !check_len(&xn, NX, "x_next_out") || !check_len(&A, NX * NX, "A_out") || !check_len(&B, NX * NU, "B_out"))
    goto done;
  if (p.substeps < 1 || !(dt > 0.0)) {
    PyErr_SetString(PyExc_ValueError, "step: need substeps >= 1 and dt > 0");
    goto done;
  }
  p.h = dt / p.substeps;
  p.theta = (const double *)theta.buf;
  if (control_step(&p, (const double *)x.buf, (const double *)u.buf, (double *)xn.buf, (double *)A.buf,
                   (double *)B.buf)) {
    PyErr_SetString(PyExc_RuntimeError, "step: the generated model failed");
    goto done;
  }
  result = Py_NewRef(Py_None);
done:
  PyBuffer_Release(&x);
  PyBuffer_Release(&u);
  PyBuffer_Release(&theta);
  PyBuffer_Release(&xn);
  PyBuffer_Release(&A);
  PyBuffer_Release(&B);
  return result;
}

static PyMethodDef methods[] = {
    {"solve", py_solve, METH_VARARGS, "Solve one NMPC problem in place; (status, iterations, cost)."},
    {"step", py_step, METH_VARARGS, "One control step of the prediction model with its Jacobians."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_nmpc", "The aquatic drone's NMPC in C.", -1, methods};

PyMODINIT_FUNC PyInit__nmpc(void) {
  /* the generated functions' work sizes must fit the static buffers */
  casadi_int sz[2][4];
  safenav_boat_step_work(&sz[0][0], &sz[0][1], &sz[0][2], &sz[0][3]);
  safenav_boat_step_jac_work(&sz[1][0], &sz[1][1], &sz[1][2], &sz[1][3]);
  for (int f = 0; f < 2; f++)
    if (sz[f][0] > WORK_ARG || sz[f][1] > WORK_ARG || sz[f][2] > WORK_IW || sz[f][3] > WORK_W) {
      PyErr_SetString(PyExc_ImportError, "_nmpc: the generated model needs larger work buffers; raise WORK_*");
      return NULL;
    }
  PyObject *m = PyModule_Create(&module);
  if (m) {
    PyModule_AddIntConstant(m, "MAX_HORIZON", MAX_H);
    PyModule_AddIntConstant(m, "OK", OK);
    PyModule_AddIntConstant(m, "MAX_ITER", MAX_ITER);
    PyModule_AddIntConstant(m, "LINE_SEARCH", LINE_SEARCH);
    PyModule_AddIntConstant(m, "QP_FAILED", QP_FAILED);
    PyModule_AddIntConstant(m, "NOT_FINITE", NOT_FINITE);
  }
  return m;
}
