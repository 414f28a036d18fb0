/* Compiled plant kernel: state derivative (eqns 5, 23) and fixed-step RK4.
 *
 * A line-by-line transcription of FlexibleArm.terms() and Plant.derivative() in
 * model.py / plant.py, which remain the reference: tests/test_kernel.py holds the two
 * equal to round-off.  The constants come precomputed from Python (flexarm._ckernel).
 * Plain C99, no Python API: loaded with ctypes, independent of the Python version.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#define MAXM 6
#define MAXN (2 + 2 * MAXM)

typedef struct {
    int m1, m2, n;
    double l1, l2, g0, M2, md1, md2;
    double v1[MAXM], v2[MAXM], Z1[MAXM * MAXM], Z2[MAXM * MAXM];
    double phi1e[MAXM], dphi1e[MAXM], phi2e[MAXM];
    double a2[MAXN], B0[MAXN * MAXN], K[2 * MAXM], D[2 * MAXM];
    double k_e, nx, ny, pox, poy;
    double w_max[2];            /* validity: largest tip deflection of each link [m] */
} model_t;

static double dot(const double *a, const double *b, int m) {
    double s = 0.0;
    for (int i = 0; i < m; i++) s += a[i] * b[i];
    return s;
}

static void matvec(const double *A, const double *x, double *y, int m) {
    for (int i = 0; i < m; i++) y[i] = dot(A + i * m, x, m);
}

/* B (n x n, row major), c, g (n), p (2), J (2 x n, row major), h (2) of eqns 3-5, 17
 * and the gravity potential *Ug: the transcription of FlexibleArm.terms_reference(). */
static void terms(const model_t *M, const double *q, const double *dq, double *B,
                  double *c, double *g, double *p, double *J, double *h, double *Ug) {
    const int m1 = M->m1, m2 = M->m2, n = M->n;
    const double *d1 = q + 2, *d2 = q + 2 + m1, *dd1 = dq + 2, *dd2 = dq + 2 + m1;
    const double l1 = M->l1, l2 = M->l2, g0 = M->g0, M2 = M->M2, md2 = M->md2;
    double Pt[2 * MAXN], Z1d1[MAXM], Z2d2[MAXM], Z1dd1[MAXM], Z2dd2[MAXM];
    int i, j, k;

    const double u1 = dot(M->phi1e, d1, m1);
    const double beta = q[1] + dot(M->dphi1e, d1, m1);
    const double u2 = dot(M->phi2e, d2, m2);
    const double a1 = q[0], a2 = a1 + beta;
    const double c1 = cos(a1), s1 = sin(a1), c2 = cos(a2), s2 = sin(a2);
    const double cb = cos(beta), sb = sin(beta);
    const double w1 = dq[0], w2 = dot(M->a2, dq, n);
    const double du1 = dot(M->phi1e, dd1, m1), du2 = dot(M->phi2e, dd2, m2);
    matvec(M->Z1, d1, Z1d1, m1);
    matvec(M->Z2, d2, Z2d2, m2);
    matvec(M->Z1, dd1, Z1dd1, m1);
    matvec(M->Z2, dd2, Z2dd2, m2);
    const double vd1 = dot(M->v1, d1, m1), vd2 = dot(M->v2, d2, m2);

    /* dp_2/dq in link-2 axes: column 0 = ra, columns of delta_1 = rb phi1e */
    const double ra0 = -cb * u1 + sb * l1, ra1 = sb * u1 + cb * l1, rb0 = sb, rb1 = cb;
    memset(Pt, 0, sizeof(double) * 2 * n);
    Pt[0] = ra0; Pt[n] = ra1;
    for (k = 0; k < m1; k++) { Pt[2 + k] = rb0 * M->phi1e[k]; Pt[n + 2 + k] = rb1 * M->phi1e[k]; }
    const double hp0 = -w1 * w1 * l1 - 2.0 * w1 * du1, hp1 = -w1 * w1 * u1;
    const double ht0 = cb * hp0 + sb * hp1, ht1 = -sb * hp0 + cb * hp1;
    const double Sms0 = -vd2, Sms1 = md2;

    /* B */
    double Ptv[MAXN], V2[MAXN];
    memset(V2, 0, sizeof(double) * n);
    for (k = 0; k < m2; k++) V2[2 + m1 + k] = M->v2[k];
    for (j = 0; j < n; j++) Ptv[j] = Pt[j] * Sms0 + Pt[n + j] * Sms1;
    const double d2Zd2 = dot(d2, Z2d2, m2);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            B[i * n + j] = M->B0[i * n + j]
                + M2 * (Pt[i] * Pt[j] + Pt[n + i] * Pt[n + j])
                + Ptv[i] * M->a2[j] + M->a2[i] * Ptv[j]
                + Pt[n + i] * V2[j] + V2[i] * Pt[n + j]
                + d2Zd2 * M->a2[i] * M->a2[j];
    B[0] += dot(d1, Z1d1, m1);

    /* c */
    const double fP0 = M2 * ht0 - w2 * w2 * md2 - 2.0 * w2 * dot(M->v2, dd2, m2);
    const double fP1 = M2 * ht1 - w2 * w2 * vd2;
    const double ca = Sms0 * ht0 + Sms1 * ht1 + 2.0 * w2 * dot(d2, Z2dd2, m2);
    for (j = 0; j < n; j++) c[j] = Pt[j] * fP0 + Pt[n + j] * fP1 + ca * M->a2[j];
    c[0] += 2.0 * w1 * dot(d1, Z1dd1, m1);
    for (k = 0; k < m1; k++) c[2 + k] -= w1 * w1 * Z1d1[k];
    for (k = 0; k < m2; k++) c[2 + m1 + k] += M->v2[k] * ht1 - w2 * w2 * Z2d2[k];

    /* g */
    const double ga = g0 * (c2 * md2 - s2 * vd2);
    for (j = 0; j < n; j++) g[j] = ga * M->a2[j] + g0 * c2 * V2[j];
    g[0] += g0 * (c1 * M->md1 - s1 * vd1) + g0 * M2 * (c1 * l1 - s1 * u1);
    for (k = 0; k < m1; k++) g[2 + k] += g0 * c1 * M->v1[k] + g0 * M2 * c1 * M->phi1e[k];

    /* tip position, Jacobian and h = dJ/dt dq */
    p[0] = c1 * l1 - s1 * u1 + c2 * l2 - s2 * u2;
    p[1] = s1 * l1 + c1 * u1 + s2 * l2 + c2 * u2;
    const double ea0 = -c2 * u2 - s2 * l2, ea1 = -s2 * u2 + c2 * l2;   /* R2 [-u2; l2] */
    for (j = 0; j < n; j++) {
        J[j] = c2 * Pt[j] - s2 * Pt[n + j] + ea0 * M->a2[j];
        J[n + j] = s2 * Pt[j] + c2 * Pt[n + j] + ea1 * M->a2[j];
    }
    for (k = 0; k < m2; k++) { J[2 + m1 + k] += -s2 * M->phi2e[k]; J[n + 2 + m1 + k] += c2 * M->phi2e[k]; }
    const double hl0 = ht0 - w2 * w2 * l2 - 2.0 * w2 * du2, hl1 = ht1 - w2 * w2 * u2;
    h[0] = c2 * hl0 - s2 * hl1;
    h[1] = s2 * hl0 + c2 * hl1;
    *Ug = g0 * (s1 * M->md1 + c1 * vd1 + M2 * (s1 * l1 + c1 * u1) + s2 * md2 + c2 * vd2);
}

/* Writes dx (2n) for state x (2n) and the inputs u = [tau (2) N m, f_ext (2) N]: the
 * joint torques and an external force at the tip in the base frame, which enters as
 * +J^T f_ext, the path of the contact force (eqn 5 with J^T (f - f_ext)); f (2) receives
 * the contact force.  Returns 0, 1 if B is not finite (a non-finite state) or 2 if B is
 * not positive definite. */
static int derivative(const model_t *M, const double *x, const double *u,
                      double *dx, double *f) {
    const int n = M->n;
    const double *q = x, *dq = x + n;
    double B[MAXN * MAXN], c[MAXN], g[MAXN], J[2 * MAXN], rhs[MAXN], p[2], h[2], Ug;
    int i, j, k;
    terms(M, q, dq, B, c, g, p, J, h, &Ug);

    /* contact, eqn 23 (unilateral) */
    const double pen = M->nx * (p[0] - M->pox) + M->ny * (p[1] - M->poy);
    f[0] = f[1] = 0.0;
    if (pen > 0.0) { f[0] = M->k_e * pen * M->nx; f[1] = M->k_e * pen * M->ny; }

    const double fn0 = f[0] - u[2], fn1 = f[1] - u[3];  /* net force of the tip on the world */
    for (j = 0; j < n; j++) rhs[j] = -c[j] - g[j] - J[j] * fn0 - J[n + j] * fn1;
    for (k = 0; k < n - 2; k++) rhs[2 + k] -= M->K[k] * q[2 + k] + M->D[k] * dq[2 + k];
    rhs[0] += u[0];
    rhs[1] += u[1];

    /* Cholesky solve B ddq = rhs */
    for (j = 0; j < n; j++) {
        double s = B[j * n + j];
        for (k = 0; k < j; k++) s -= B[j * n + k] * B[j * n + k];
        if (!(s > 0.0)) return isnan(s) ? 1 : 2;       /* NaN: a non-finite state */
        const double Ljj = sqrt(s);
        B[j * n + j] = Ljj;
        for (i = j + 1; i < n; i++) {
            double t = B[i * n + j];
            for (k = 0; k < j; k++) t -= B[i * n + k] * B[j * n + k];
            B[i * n + j] = t / Ljj;
        }
    }
    for (i = 0; i < n; i++) {
        double t = rhs[i];
        for (k = 0; k < i; k++) t -= B[i * n + k] * rhs[k];
        rhs[i] = t / B[i * n + i];
    }
    for (i = n - 1; i >= 0; i--) {
        double t = rhs[i];
        for (k = i + 1; k < n; k++) t -= B[k * n + i] * rhs[k];
        rhs[i] = t / B[i * n + i];
    }
    memcpy(dx, dq, sizeof(double) * n);
    memcpy(dx + n, rhs, sizeof(double) * n);
    return 0;
}

/* Public: the dynamics terms at (q, dq) = buf[0:2n]; writes B, c, g, p, J, h, Ug
 * consecutively into buf from offset 2n (see FlexibleArm.terms). */
void flexarm_terms(const model_t *M, double *buf) {
    const int n = M->n;
    double *B = buf + 2 * n, *c = B + n * n, *g = c + n, *p = g + n, *J = p + 2, *h = J + 2 * n;
    terms(M, buf, buf + n, B, c, g, p, J, h, h + 2);
}

/* Public: one derivative with the inputs u = [tau (2), f_ext (2)]; returns 0, 1
 * (non-finite result) or 2 (B not SPD). */
int flexarm_derivative(const model_t *M, const double *x, const double *u, double *dx) {
    double f[2];
    int err = derivative(M, x, u, dx, f);
    if (err) return err;
    for (int i = 0; i < 2 * M->n; i++) if (!isfinite(dx[i])) return 1;
    return 0;
}

/* A state derivative in the form rk4 takes: 0, 1 or 2 as derivative(); tau: the inputs
 * held over the step (the plant's u = [tau, f_ext], the rigid equivalent's tau). */
typedef int (*deriv_t)(const model_t *M, const double *x, const double *tau, double *dx);

static int plant_derivative(const model_t *M, const double *x, const double *u,
                            double *dx) {
    double f[2];
    return derivative(M, x, u, dx, f);
}

/* The kernel's one RK4: nsteps classical steps of length h of dx/dt = deriv(x, tau) from
 * x (N values), tau held, into y (N); x is only read.  Returns 0, 1 (a non-finite state)
 * or deriv's error (2: B not positive definite, or singular). */
static int rk4(const model_t *M, deriv_t deriv, int N, const double *x, const double *tau,
               double h, int nsteps, double *y) {
    double k1[2 * MAXN], k2[2 * MAXN], k3[2 * MAXN], k4[2 * MAXN], z[2 * MAXN];
    memcpy(y, x, sizeof(double) * N);
    for (int s = 0; s < nsteps; s++) {
        int err = deriv(M, y, tau, k1);
        for (int i = 0; i < N && !err; i++) z[i] = y[i] + 0.5 * h * k1[i];
        if (!err) err = deriv(M, z, tau, k2);
        for (int i = 0; i < N && !err; i++) z[i] = y[i] + 0.5 * h * k2[i];
        if (!err) err = deriv(M, z, tau, k3);
        for (int i = 0; i < N && !err; i++) z[i] = y[i] + h * k3[i];
        if (!err) err = deriv(M, z, tau, k4);
        if (err) return err;
        for (int i = 0; i < N; i++) y[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        for (int i = 0; i < N; i++) if (!isfinite(y[i])) return 1;
    }
    return 0;
}

/* Public, the one stepper (Plant.step is its reference): nsteps RK4 steps of length h
 * from x (2n) with the inputs u = [tau (2) N m, f_ext (2) N] held, then, when check is
 * non-zero, the model's validity (Plant.invalid_state: each link tip deflected by at
 * most w_max[i]).  Returns 0 with x advanced, or the reason with x unchanged: 1 a
 * non-finite state, 2 B not positive definite, 3 a link tip beyond w_max. */
int flexarm_step(const model_t *M, double *x, const double *u, double h, int nsteps,
                 int check) {
    double y[2 * MAXN];
    int err = rk4(M, plant_derivative, 2 * M->n, x, u, h, nsteps, y);
    if (!err && check) {
        const double w1 = dot(M->phi1e, y + 2, M->m1), w2 = dot(M->phi2e, y + 2 + M->m1, M->m2);
        if (!(fabs(w1) <= M->w_max[0] && fabs(w2) <= M->w_max[1])) err = 3;
    }
    if (!err) memcpy(x, y, sizeof(double) * 2 * M->n);
    return err;
}

/* Public: flexarm_step with the validity check, in the form of a native stepper
 * int advance(const void *model, double *x, const double *u, double h, int n),
 * u = [tau (2), f_ext (2)]. */
int flexarm_step_valid(const void *M, double *x, const double *u, double h, int nsteps) {
    return flexarm_step((const model_t *)M, x, u, h, nsteps, 1);
}

/* Public: what the plant shows of state x (2n) (Plant.observe, the reference): obs =
 * [p (2) m, dp = J dq (2) m/s, f (2) N (eqn 23), energy J: kinetic + gravity + link
 * elastic + contact spring]. */
void flexarm_observe(const void *model, const double *x, double *obs) {
    const model_t *M = (const model_t *)model;
    const int n = M->n;
    const double *q = x, *dq = x + n;
    double B[MAXN * MAXN], c[MAXN], g[MAXN], J[2 * MAXN], p[2], h[2], Ug, Bdq[MAXN];
    terms(M, q, dq, B, c, g, p, J, h, &Ug);
    const double pen = M->nx * (p[0] - M->pox) + M->ny * (p[1] - M->poy);
    double f0 = 0.0, f1 = 0.0, Uc = 0.0;
    if (pen > 0.0) { f0 = M->k_e * pen * M->nx; f1 = M->k_e * pen * M->ny; Uc = 0.5 * M->k_e * pen * pen; }
    matvec(B, dq, Bdq, n);
    double Ue = 0.0;
    for (int k = 0; k < n - 2; k++) Ue += q[2 + k] * (M->K[k] * q[2 + k]);
    obs[0] = p[0]; obs[1] = p[1];
    obs[2] = dot(J, dq, n); obs[3] = dot(J + n, dq, n);
    obs[4] = f0; obs[5] = f1;
    obs[6] = 0.5 * dot(dq, Bdq, n) + Ug + 0.5 * Ue + Uc;
}

/* ------------------------------------------------------------------ control law
 * One sample of the composite controller (control.py, CompositeController.step, the
 * reference; tests/test_kernel.py holds the two equal to round-off): eqn 7, the slow law
 * of scheme 1 (eqns 20-21) or 2 (eqns 27-31) with the integral along the plane (k_It),
 * eqn 19 on z = K delta with the washouts, the actuator limit.  The constants come precomputed from Python (flexarm._ckernel). */
typedef struct {
    model_t arm;                  /* the controller's model of the arm (no contact) */
    int scheme, fast_control, z_s_at_state, slow_kinematics;  /* 0 exact 1 rigid 2 first */
    double k_P, k_D, k_F, k_I, k_A, k_V, T_s, epsilon;
    double pc[5];                 /* exact ZOH of eqn 31: a11, a12, b1, a22, b2 */
    double a_w, a_v, u_f_share, tau_max[2];
    double K1[2 * 2 * MAXM], K2[2 * 2 * MAXM];     /* 2 x m, row major */
    double p_start[2], p_goal[2], t_move, f_goal[2], t_force;
    double k_It, P_t[4];          /* integral along the plane: gain, projector (row major) */
    int bumpless;                 /* the washouts start at the first sample's z_f, dz_f */
    double bumpless_tol;          /* ... when its tip is this near p_start [m] */
} law_t;

/* trajectory.quintic: value, first and second derivative of start -> goal in T */
static void quintic(double t, double T, const double *start, const double *goal,
                    double *s0, double *s1, double *s2) {
    for (int i = 0; i < 2; i++) {
        const double d = goal[i] - start[i];
        if (T <= 0.0 || t >= T) { s0[i] = start[i] + d; s1[i] = 0.0 * d; s2[i] = 0.0 * d; continue; }
        if (t <= 0.0) { s0[i] = start[i]; s1[i] = 0.0 * d; s2[i] = 0.0 * d; continue; }
        const double r = t / T, r2 = r * r;
        const double s = r2 * r * (10.0 - 15.0 * r + 6.0 * r2);
        const double ds = 30.0 * r2 * (1.0 - 2.0 * r + r2) / T;
        const double dds = 60.0 * r * (1.0 - 3.0 * r + 2.0 * r2) / (T * T);
        s0[i] = start[i] + s * d; s1[i] = ds * d; s2[i] = dds * d;
    }
}

/* x = A^-1 b for a 2 x 2 A (row major, leading dimension lda); 0, or 1 if singular */
static int solve2(const double *A, int lda, const double *b, double *x) {
    const double a = A[0], bb = A[1], c = A[lda], d = A[lda + 1];
    const double det = a * d - bb * c;
    if (!(det != 0.0) || !isfinite(det)) return 1;
    x[0] = (d * b[0] - bb * b[1]) / det;
    x[1] = (a * b[1] - c * b[0]) / det;
    return 0;
}

static double clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* One sample (out, the state advanced) or, with fast != NULL, the fast variables only. */
static int control_sample(const law_t *L, double *state, const double *meas, double *out,
                          double *fast) {
    const model_t *M = &L->arm;
    const int n = M->n, m = n - 2;
    const double *theta = meas, *dtheta = meas + 2, *delta = meas + 4, *ddelta = meas + 4 + m;
    const double *f = meas + 4 + 2 * m;
    const double *xi = state + 1, *p_c = state + 3, *dp_c = state + 5, *w = state + 7,
                 *v = state + 7 + m, *eta = state + 7 + 2 * m;
    double q[MAXN], dq[MAXN], q0[MAXN], dq0[MAXN];
    double B[MAXN * MAXN], c[MAXN], g[MAXN], p[2], J[2 * MAXN], h[2], Ug;
    double rB[MAXN * MAXN], rc[MAXN], rg[MAXN], rp[2], rJ[2 * MAXN], rh[2];
    double ns[10 + 4 * MAXM], o[12], hw[2 * MAXM], hv[2 * MAXM];
    memset(q0, 0, sizeof q0); memset(dq0, 0, sizeof dq0);
    q[0] = q0[0] = theta[0]; q[1] = q0[1] = theta[1];
    dq[0] = dq0[0] = dtheta[0]; dq[1] = dq0[1] = dtheta[1];
    for (int i = 0; i < m; i++) { q[2 + i] = delta[i]; dq[2 + i] = ddelta[i]; }
    terms(M, q, dq, B, c, g, p, J, h, &Ug);             /* at the measured state */
    terms(M, q0, dq0, rB, rc, rg, rp, rJ, rh, &Ug);    /* overbar: delta = 0 */

    /* the tip the slow law uses (slow_kinematics) */
    double ps[2], dps[2];
    for (int r = 0; r < 2; r++) {
        const double *Jr = J + r * n, *rJr = rJ + r * n;
        if (L->slow_kinematics == 0) {
            ps[r] = p[r]; dps[r] = dot(Jr, dq, n);
        } else if (L->slow_kinematics == 1) {
            ps[r] = rp[r]; dps[r] = rJr[0] * dq[0] + rJr[1] * dq[1];
        } else {
            ps[r] = rp[r] + dot(rJr + 2, delta, m); dps[r] = dot(rJr, dq, n);
        }
    }
    const double t = state[0] * L->T_s;
    double p_d[2], dp_d[2], ddp_d[2], f_d[2], df[2], ddf[2], e_f[2], u_s[2];
    const double zero[2] = {0.0, 0.0};
    quintic(t, L->t_move, L->p_start, L->p_goal, p_d, dp_d, ddp_d);
    quintic(t, L->t_force, zero, L->f_goal, f_d, df, ddf);
    memcpy(ns, state, sizeof(double) * (10 + 2 * m));
    memcpy(hw, w, sizeof(double) * m);                   /* the washouts at this sample */
    memcpy(hv, v, sizeof(double) * m);
    for (int i = 0; i < 2; i++) e_f[i] = f_d[i] - f[i];
    double p_i[2];                                       /* k_It eta, and eta advanced */
    for (int i = 0; i < 2; i++) {
        p_i[i] = L->k_It * eta[i];
        if (L->k_It > 0.0)                               /* else eta stays */
            ns[7 + 2 * m + i] = eta[i] + L->T_s * (L->P_t[2 * i] * (p_d[0] - ps[0])
                                                   + L->P_t[2 * i + 1] * (p_d[1] - ps[1]));
    }
    if (L->scheme == 1) {                                /* eqns 20-21 */
        double e[2];
        for (int i = 0; i < 2; i++)
            e[i] = L->k_P * ((p_d[i] + (L->k_F * e_f[i] + L->k_I * xi[i]) / L->k_P + p_i[i])
                             - ps[i]);
        for (int j = 0; j < 2; j++)
            u_s[j] = (rJ[j] * e[0] + rJ[n + j] * e[1]) - L->k_D * dtheta[j];
        for (int i = 0; i < 2; i++) ns[1 + i] = xi[i] + L->T_s * e_f[i];
    } else {                                             /* eqns 27-31 */
        double a_s[2], y[2];
        for (int i = 0; i < 2; i++) {
            const double ddp_c = (e_f[i] - L->k_V * dp_c[i]) / L->k_A;
            const double p_r = p_d[i] + p_c[i] + p_i[i], dp_r = dp_d[i] + dp_c[i], ddp_r = ddp_d[i] + ddp_c;
            a_s[i] = ddp_r + L->k_D * (dp_r - dps[i]) + L->k_P * (p_r - ps[i]) - rh[i];
        }
        if (solve2(rJ, n, a_s, y)) return 2;
        for (int j = 0; j < 2; j++) u_s[j] = (rB[j * n] * y[0] + rB[j * n + 1] * y[1]) + rc[j];
        for (int i = 0; i < 2; i++) {
            ns[3 + i] = L->pc[0] * p_c[i] + L->pc[1] * dp_c[i] + L->pc[2] * e_f[i];
            ns[5 + i] = L->pc[3] * dp_c[i] + L->pc[4] * e_f[i];
        }
    }
    double u_f[2] = {0.0, 0.0};
    if (L->fast_control || fast) {                       /* eqns 8, 12, 19 */
        const double *sB = L->z_s_at_state ? B : rB, *sc = L->z_s_at_state ? c : rc,
                     *sg = L->z_s_at_state ? g : rg, *sJ = L->z_s_at_state ? J : rJ;
        double r[2], y[2], dz[MAXN], zf[MAXN];
        r[0] = u_s[0] - sc[0]; r[1] = u_s[1] - sc[1];
        if (solve2(sB, n, r, y)) return 2;
        for (int i = 0; i < m; i++) {
            const double *Bi = sB + (2 + i) * n;
            const double z_s = -(Bi[0] * y[0] + Bi[1] * y[1]) - sc[2 + i] - sg[2 + i]
                               - (sJ[2 + i] * f[0] + sJ[n + 2 + i] * f[1]);
            zf[i] = M->K[i] * delta[i] - z_s;
            dz[i] = L->epsilon * M->K[i] * ddelta[i];
        }
        const double d0 = p[0] - L->p_start[0], d1 = p[1] - L->p_start[1];
        if (L->bumpless && state[9 + 2 * m] != 0.0       /* the run's first sample, */
            && sqrt(d0 * d0 + d1 * d1) <= L->bumpless_tol) {   /* consistent */
            memcpy(hw, zf, sizeof(double) * m);
            memcpy(hv, dz, sizeof(double) * m);
        }
        if (fast) {                                      /* the fast variables only */
            for (int i = 0; i < m; i++) { fast[i] = dz[i] - hv[i]; fast[m + i] = zf[i] - hw[i]; }
            return 0;
        }
        for (int j = 0; j < 2; j++) {
            double a = 0.0, b = 0.0;
            for (int i = 0; i < m; i++) {
                a += L->K1[j * m + i] * (dz[i] - hv[i]);
                b += L->K2[j * m + i] * (zf[i] - hw[i]);
            }
            u_f[j] = a + b;
        }
        for (int i = 0; i < m; i++) {
            ns[7 + i] = hw[i] + L->a_w * (zf[i] - hw[i]);
            ns[7 + m + i] = hv[i] + L->a_v * (dz[i] - hv[i]);
        }
    }
    double base[2];                                      /* eqns 7, 16 */
    for (int j = 0; j < 2; j++) base[j] = g[j] + (J[j] * f[0] + J[n + j] * f[1]) + u_s[j];
    const double *lim = L->tau_max;
    if (fabs(base[0] + u_f[0]) > lim[0] || fabs(base[1] + u_f[1]) > lim[1]) {
        /* saturated: the fast action yields first; xi, the washouts and eta are held */
        for (int j = 0; j < 2; j++) {
            const double ul = L->u_f_share * lim[j];
            u_f[j] = clip(u_f[j], -ul, ul);
        }
        memcpy(ns + 1, xi, sizeof(double) * 2);
        memcpy(ns + 7, hw, sizeof(double) * m);
        memcpy(ns + 7 + m, hv, sizeof(double) * m);
        memcpy(ns + 7 + 2 * m, eta, sizeof(double) * 2);
    }
    for (int j = 0; j < 2; j++) {
        o[j] = clip(base[j] + u_f[j], -lim[j], lim[j]);
        o[2 + j] = u_s[j]; o[4 + j] = u_f[j]; o[6 + j] = p_d[j]; o[8 + j] = f_d[j];
        o[10 + j] = p[j];
    }
    if (!isfinite(o[0]) || !isfinite(o[1])) return 1;
    ns[0] = state[0] + 1.0;
    ns[9 + 2 * m] = 0.0;                                 /* no longer the first sample */
    memcpy(state, ns, sizeof(double) * (10 + 2 * m));
    memcpy(out, o, sizeof o);
    return 0;
}

/* Public: one sample at t_k = state[0] T_s.  state = [k, xi (2), p_c (2), dp_c (2), w (m),
 * v (m), eta (2), first (1 or 0)] is advanced in place; meas = [theta (2), dtheta (2), delta (m), ddelta (m), f (2)];
 * out = [tau, u_s, u_f, p_d, f_d, p] (2 each).  Returns 0, or 1 (a non-finite torque) /
 * 2 (a singular 2 x 2 system: B_tt, or J_theta in scheme 2) with state and out unchanged. */
int flexarm_control_step(const law_t *L, double *state, const double *meas, double *out) {
    return control_sample(L, state, meas, out, NULL);
}

/* Public: the fast variables (dz_f/dt_f - v, z_f - w) (2m) that the sample at state,
 * meas feeds to eqn 19 (CompositeController.fast_variables), whether or not u_f acts;
 * state is not changed.  Returns 0, or 2 as flexarm_control_step. */
int flexarm_fast_variables(const law_t *L, const double *state, const double *meas,
                           double *fast) {
    return control_sample(L, (double *)state, meas, NULL, fast);
}

/* ------------------------------------------------------------------ rigid equivalent
 * Eqn 13 on the plane (design.linearize.RigidEquivalent, the reference): y = [theta (2),
 * dtheta (2)], theta'' = B_bar_tt^-1 (tau - c_bar - g_bar - J_bar^T f), the overbar terms
 * at delta = 0 and f of eqn 23 at the rigid tip. */
static int rigid_derivative(const model_t *M, const double *y, const double *tau,
                            double *dy) {
    const int n = M->n;
    double q[MAXN] = {0}, dq[MAXN] = {0}, B[MAXN * MAXN], c[MAXN], g[MAXN], J[2 * MAXN];
    double p[2], h[2], Ug, r[2];
    q[0] = y[0]; q[1] = y[1]; dq[0] = y[2]; dq[1] = y[3];
    terms(M, q, dq, B, c, g, p, J, h, &Ug);
    const double pen = M->nx * (p[0] - M->pox) + M->ny * (p[1] - M->poy);
    double f0 = 0.0, f1 = 0.0;
    if (pen > 0.0) { f0 = M->k_e * pen * M->nx; f1 = M->k_e * pen * M->ny; }
    for (int j = 0; j < 2; j++) r[j] = tau[j] - c[j] - g[j] - (J[j] * f0 + J[n + j] * f1);
    dy[0] = y[2]; dy[1] = y[3];
    return solve2(B, n, r, dy + 2) ? 2 : 0;
}

/* Public: nsteps RK4 steps (the kernel's rk4) of length h of eqn 13 from y (4) with tau
 * (2) held, in place; 0, or 1 (a non-finite state) / 2 (B_bar_tt singular) with y
 * unchanged. */
int flexarm_rigid_step(const void *model, double *y, const double *tau, double h,
                       int nsteps) {
    double z[4];
    int err = rk4((const model_t *)model, rigid_derivative, 4, y, tau, h, nsteps, z);
    if (!err) memcpy(y, z, sizeof z);
    return err;
}

/* ------------------------------------------------------------------ the sampled loop
 * What a controller with m modes reads from plant state x (closedloop._measure and the
 * contact force): meas = [theta, dtheta, delta[modes], ddelta[modes], f], the force
 * from obs (flexarm_observe of x). */
static void measure(const model_t *P, int m, const int32_t *modes, const double *x,
                    const double *obs, double *meas) {
    const int np_ = P->n;
    meas[0] = x[0]; meas[1] = x[1]; meas[2] = x[np_]; meas[3] = x[np_ + 1];
    for (int i = 0; i < m; i++) {
        meas[4 + i] = x[2 + modes[i]];
        meas[4 + m + i] = x[np_ + 2 + modes[i]];
    }
    meas[4 + 2 * m] = obs[4]; meas[5 + 2 * m] = obs[5];
}

/* Phi over one sample (closedloop.SampledLoop.__call__ and jacobian, the reference: the
 * same kernel calls in the same order, so the same bits).  X = [x (2 n_p), xi (2), p_c
 * (2), dp_c (2), w (m), v (m), eta (2), and with delay > 0 tau_prev (2)]; the controller
 * (L, m modes) reads theta, dtheta, the plant modes modes[0..m-1] of delta, ddelta, and
 * the contact force of eqn 23; the sample is k_hold; the plant takes delay RK4 steps of
 * h with tau_prev, then nsub - delay with the new torque (f_ext = 0). */
static int loop_map(const model_t *P, const law_t *L, const int32_t *modes, int delay,
                    int nsub, double h, double k_hold, const double *X, double *Y) {
    const int np_ = P->n, m = L->arm.n - 2, nx = 2 * np_;
    double meas[6 + 2 * MAXM], obs[7], S[10 + 2 * MAXM], out[12], u[4] = {0.0, 0.0, 0.0, 0.0};
    flexarm_observe(P, X, obs);
    measure(P, m, modes, X, obs, meas);
    S[0] = k_hold;
    memcpy(S + 1, X + nx, sizeof(double) * (8 + 2 * m));
    S[9 + 2 * m] = 0.0;                                   /* not the run's first sample */
    int err = control_sample(L, S, meas, out, NULL);
    if (err) return 10 + err;
    memcpy(Y, X, sizeof(double) * nx);
    if (delay) {
        u[0] = X[nx + 8 + 2 * m]; u[1] = X[nx + 9 + 2 * m];
        if ((err = flexarm_step(P, Y, u, h, delay, 0))) return err;
    }
    if (delay < nsub) {
        u[0] = out[0]; u[1] = out[1];
        if ((err = flexarm_step(P, Y, u, h, nsub - delay, 0))) return err;
    }
    memcpy(Y + nx, S + 1, sizeof(double) * (8 + 2 * m));
    if (delay) { Y[nx + 8 + 2 * m] = out[0]; Y[nx + 9 + 2 * m] = out[1]; }
    return 0;
}

/* Public: Y = Phi(X) (N values) and, when jac != NULL, d Phi / dX (N x N, row-major) by
 * central differences with steps[i] along X_i: column i is (Phi(X + s e_i) - Phi(X - s
 * e_i)) / (2 s), X +- s e_i formed as numpy does, zeros added and subtracted (so -0.0
 * stays as there; closedloop.central_jacobian).  Returns 0, or the first failure: 1 / 2 the plant (flexarm_step),
 * 11 / 12 the law (flexarm_control_step's 1 / 2), 20 N out of range. */
int flexarm_loop_jacobian(const void *plant, const void *law, const int32_t *modes,
                          int delay, int nsub, double h, double k_hold, int N,
                          const double *X, const double *steps, double *Y, double *jac) {
    const model_t *P = (const model_t *)plant;
    const law_t *L = (const law_t *)law;
    const int m = L->arm.n - 2;
    if (N != 2 * P->n + 8 + 2 * m + (delay ? 2 : 0) || N > 4 * MAXN + 8) return 20;
    double Xp[4 * MAXN + 8], Yp[4 * MAXN + 8], Ym[4 * MAXN + 8];
    int err = loop_map(P, L, modes, delay, nsub, h, k_hold, X, Y);
    for (int i = 0; jac && !err && i < N; i++) {
        const double s = steps[i];
        for (int j = 0; j < N; j++) Xp[j] = X[j] + 0.0;
        Xp[i] = X[i] + s;
        if ((err = loop_map(P, L, modes, delay, nsub, h, k_hold, Xp, Yp))) break;
        for (int j = 0; j < N; j++) Xp[j] = X[j] - 0.0;
        Xp[i] = X[i] - s;
        if ((err = loop_map(P, L, modes, delay, nsub, h, k_hold, Xp, Ym))) break;
        for (int r = 0; r < N; r++) jac[r * N + i] = (Yp[r] - Ym[r]) / (2.0 * s);
    }
    return err;
}

/* Public: samples k0 .. N of the sampled closed loop (closedloop.simulate_closed_loop's
 * loop, the reference: the same kernel calls on the same values, so the same bits), each
 * sample taken whole or not at all.  In/out: x (2 n_p) the plant at t_k0, S (10 + 2m)
 * the controller state (CompositeController.pack_state), held[0..1] the torque of the
 * previous sample (held_set: whether there is one; the first acts at once), last (12)
 * the previous sample's outputs [tau, u_s, u_f, p_d, f_d, p] (the row t_N holds them).
 * Out: rows k of xs ((N + 1) x 2 n_p) and rec ((N + 1) x 14: f, p, tau, u_s, u_f, p_d,
 * f_d).  F: the external tip force per plant step ((N nsub + 1) x 2, closedloop.
 * tip_force_schedule) or NULL.  The plant takes delay steps of h with the previous
 * torque, then nsub - delay with the new one.  Returns N + 1 when row N is written, or
 * the sample k that the Python loop must take (nothing of it written): the law declines
 * (a singular system, a non-finite torque), the plant step fails, or, with guard, a
 * link tip comes within 1e-9 of its validity bound (Plant.invalid_state decides). */
int flexarm_closed_loop(const void *plant, const void *law, const int32_t *modes,
                        int delay, int nsub, double h, int k0, int N, int guard,
                        const double *F, double *x, double *S, double *held, int *held_set,
                        double *last, double *xs, double *rec) {
    const model_t *P = (const model_t *)plant;
    const law_t *L = (const law_t *)law;
    const int np_ = P->n, m = L->arm.n - 2, nx = 2 * np_, ns = 10 + 2 * m;
    double meas[6 + 2 * MAXM], obs[7], S1[10 + 2 * MAXM], out[12], u[4], y[2 * MAXN];
    for (int k = k0; k <= N; k++) {
        flexarm_observe(P, x, obs);
        memcpy(S1, S, sizeof(double) * ns);
        if (k < N || N == 0) {
            measure(P, m, modes, x, obs, meas);
            if (control_sample(L, S1, meas, out, NULL)) return k;
        } else {
            memcpy(out, last, sizeof out);
        }
        if (k < N) {                               /* the plant over the sample, on y */
            memcpy(y, x, sizeof(double) * nx);
            for (int j = 0; j < nsub; j++) {
                const double *tau = (j < delay && *held_set) ? held : out;
                u[0] = tau[0]; u[1] = tau[1];
                u[2] = F ? F[2 * (k * nsub + j)] : 0.0;
                u[3] = F ? F[2 * (k * nsub + j) + 1] : 0.0;
                if (flexarm_step(P, y, u, h, 1, 0)) return k;
            }
            if (guard) {
                const double w1 = dot(P->phi1e, y + 2, P->m1);
                const double w2 = dot(P->phi2e, y + 2 + P->m1, P->m2);
                const double s = 1.0 - 1e-9;
                if (!(fabs(w1) <= s * P->w_max[0] && fabs(w2) <= s * P->w_max[1])) return k;
                for (int i = 0; i < nx; i++) if (!isfinite(y[i])) return k;
            }
        }
        /* the sample is taken: write it */
        memcpy(xs + (size_t)k * nx, x, sizeof(double) * nx);
        double *r = rec + (size_t)k * 14;
        r[0] = obs[4]; r[1] = obs[5]; r[2] = obs[0]; r[3] = obs[1];
        memcpy(r + 4, out, sizeof(double) * 10);
        memcpy(last, out, sizeof out);
        memcpy(S, S1, sizeof(double) * ns);
        if (k == N) return N + 1;
        memcpy(x, y, sizeof(double) * nx);
        held[0] = out[0]; held[1] = out[1]; *held_set = 1;
    }
    return N + 1;
}
