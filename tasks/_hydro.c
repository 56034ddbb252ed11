/* Hydrodynamics of surface vessels as a MuJoCo mjcb_passive callback, in C.
 *
 * MuJoCo has one passive callback per process, called on every forward pass of every model.
 * This one acts only on models that carry a numeric named "...safenav_hydro" (the packed
 * parameter vector, layout in tasks/hydrodynamics.py), adds its forces to d->qfrc_passive in
 * place, reads only the m and d it is given, and first calls the callback that was installed
 * before it (chaining), if any. A numpy reference implementation of the same forces lives in
 * tasks/hydrodynamics.py; tests/test_hydrodynamics.py checks that the two agree.
 *
 * Forces (paper, "Aquatic drone"; docs/design.md, "Robot parameters"):
 *   drag      -(1/2 rho C_F A v|v| + D v) per body axis on the velocity relative to the
 *             water current, -(1/2 rho C_M I w|w| + D w) per body axis on the angular rate;
 *   buoyancy  rho g C_b A_sub(depth) dx upward at sample points along each hull, with A_sub
 *             the submerged circle-segment area of the hull's cross-section (as VRX does),
 *             so heave, roll and pitch all change the submerged volume and its centre. */
#include <math.h>
#include <string.h>
#include <mujoco/mujoco.h>

#define HYDRO_NAME "safenav_hydro"
#define HYDRO_VERSION 1

enum {
  P_VERSION = 0, P_BODY, P_RHO, P_CB, P_WATER,
  P_CF = 5,        /* C_Fx C_Fy C_Fz C_Mx C_My C_Mz */
  P_AREA = 11,     /* A_x A_y A_z I_x I_y I_z */
  P_LIN = 17,      /* linear damping, 6 */
  P_NHULL = 23, P_RADIUS, P_LENGTH, P_NSAMPLE,
  P_CURRENT = 27,  /* cx cy amplitude wavelength phase */
  P_HULLS = 32     /* x y z per hull, body frame */
};

typedef void (*passive_fn)(const mjModel *, mjData *);
static passive_fn previous = NULL;

void safenav_set_previous(passive_fn fn) { previous = fn; }
int safenav_header_version(void) { return mjVERSION_HEADER; }

static const mjtNum *find_params(const mjModel *m, int *size) {
  static const size_t n = sizeof(HYDRO_NAME) - 1;
  for (int i = 0; i < m->nnumeric; i++) {
    const char *name = m->names + m->name_numericadr[i];
    size_t len = strlen(name);
    if (len >= n && strcmp(name + len - n, HYDRO_NAME) == 0) {
      *size = m->numeric_size[i];
      return m->numeric_data + m->numeric_adr[i];
    }
  }
  return NULL;
}

/* current at world (x, y): uniform drift plus a cellular field */
void safenav_current(const mjtNum *p, mjtNum x, mjtNum y, mjtNum out[2]) {
  mjtNum amp = p[P_CURRENT + 2], lam = p[P_CURRENT + 3], ph = p[P_CURRENT + 4];
  out[0] = p[P_CURRENT];
  out[1] = p[P_CURRENT + 1];
  if (amp != 0 && lam > 0) {
    mjtNum k = 2 * mjPI / lam;
    out[0] += amp * sin(k * y + ph);
    out[1] += amp * cos(k * x + ph);
  }
}

/* submerged area of a circle of radius r whose centre lies h below the water line */
static mjtNum submerged_area(mjtNum r, mjtNum h) {
  if (h >= r) return mjPI * r * r;
  if (h <= -r) return 0;
  return r * r * (mjPI - acos(h / r)) + h * sqrt(r * r - h * h);
}

/* add the vessel forces of parameter vector p to qfrc (the body's free-joint dofs) */
int safenav_hydro_forces(const mjModel *m, const mjData *d, const mjtNum *p, int size, mjtNum *qfrc) {
  if (size < P_HULLS || (int)p[P_VERSION] != HYDRO_VERSION) return -1;
  int nhull = (int)p[P_NHULL], nsample = (int)p[P_NSAMPLE], body = (int)p[P_BODY];
  if (size < P_HULLS + 3 * nhull || body <= 0 || body >= m->nbody) return -1;
  int jnt = m->body_jntadr[body];
  if (jnt < 0 || m->jnt_type[jnt] != mjJNT_FREE) return -1;
  int dof = m->jnt_dofadr[jnt];
  const mjtNum *pos = d->xpos + 3 * body, *R = d->xmat + 9 * body;
  const mjtNum *vel = d->qvel + dof;
  mjtNum rho = p[P_RHO], g = -m->opt.gravity[2];
  mjtNum force[3] = {0, 0, 0}, torque[3] = {0, 0, 0}; /* world force, body-frame torque */

  /* drag, body frame, on velocity relative to the current */
  mjtNum cur[2], rel[3], vb[3];
  safenav_current(p, pos[0], pos[1], cur);
  rel[0] = vel[0] - cur[0];
  rel[1] = vel[1] - cur[1];
  rel[2] = vel[2];
  for (int i = 0; i < 3; i++) vb[i] = R[i] * rel[0] + R[3 + i] * rel[1] + R[6 + i] * rel[2];
  mjtNum fb[3];
  for (int i = 0; i < 3; i++) {
    fb[i] = -(0.5 * rho * p[P_CF + i] * p[P_AREA + i] * vb[i] * fabs(vb[i]) + p[P_LIN + i] * vb[i]);
    mjtNum w = vel[3 + i];
    torque[i] -= 0.5 * rho * p[P_CF + 3 + i] * p[P_AREA + 3 + i] * w * fabs(w) + p[P_LIN + 3 + i] * w;
  }
  for (int i = 0; i < 3; i++) force[i] += R[3 * i] * fb[0] + R[3 * i + 1] * fb[1] + R[3 * i + 2] * fb[2];

  /* buoyancy at sample points along each hull */
  mjtNum radius = p[P_RADIUS], length = p[P_LENGTH], water = p[P_WATER];
  mjtNum dx = nsample > 0 ? length / nsample : 0;
  mjtNum tw[3] = {0, 0, 0}; /* world torque about the body origin */
  for (int h = 0; h < nhull; h++) {
    const mjtNum *hull = p + P_HULLS + 3 * h;
    for (int s = 0; s < nsample; s++) {
      mjtNum local[3] = {hull[0] + length * ((s + 0.5) / nsample - 0.5), hull[1], hull[2]};
      mjtNum arm[3];
      for (int i = 0; i < 3; i++) arm[i] = R[3 * i] * local[0] + R[3 * i + 1] * local[1] + R[3 * i + 2] * local[2];
      mjtNum depth = water - (pos[2] + arm[2]);
      mjtNum f = rho * g * p[P_CB] * submerged_area(radius, depth) * dx;
      force[2] += f;
      tw[0] += arm[1] * f;  /* arm x (0, 0, f) */
      tw[1] -= arm[0] * f;
    }
  }
  for (int i = 0; i < 3; i++) torque[i] += R[i] * tw[0] + R[3 + i] * tw[1] + R[6 + i] * tw[2];

  for (int i = 0; i < 3; i++) {
    qfrc[dof + i] += force[i];
    qfrc[dof + 3 + i] += torque[i];
  }
  return 0;
}

/* the mjcb_passive callback */
void safenav_hydro_passive(const mjModel *m, mjData *d) {
  if (previous) previous(m, d);
  int size = 0;
  const mjtNum *p = find_params(m, &size);
  if (p) safenav_hydro_forces(m, d, p, size, d->qfrc_passive);
}

/* Python side: the module only exists so that setuptools builds and installs the library. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

static PyObject *header_version(PyObject *self, PyObject *args) { return PyLong_FromLong(mjVERSION_HEADER); }

static PyMethodDef methods[] = {
    {"header_version", header_version, METH_NOARGS, "mjVERSION_HEADER this library was compiled against."},
    {NULL, NULL, 0, NULL},
};
static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "tasks._hydro", NULL, -1, methods};
PyMODINIT_FUNC PyInit__hydro(void) { return PyModule_Create(&module); }
