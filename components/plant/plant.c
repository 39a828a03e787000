/* Plant: two-link planar manipulator, the C twin of plant_model.py / Plant.py.
 *
 * M(q) ddq + C(q, dq) dq + G(q) = tau + tau_ext (eq. 8, 47-50), integrated over each
 * communication step with classic RK4 in n = max(1, ceil(h / h_max - 1e-9)) equal
 * substeps of h / n, the torques held (ftcfmu_core.rk4_steps / substeps). joint_accel
 * is plant_model.joint_accel with the parameter-only terms computed once at initialize;
 * every remaining operation is done in the Python order, so both give the same doubles.
 * paper_eq50 = true evaluates eq. 50 as printed (G11 with m1 lc2, C12 with dq1).
 *
 * Model Exchange: the continuous states are x = (q, dq) (the outputs q[i], dq[i] are the
 * state variables), their derivatives rhs() below, the same function each RK4 stage of
 * do_step calls. No events.
 */
#include <math.h>
#include <string.h>

#include "plant_config.h"

/* Round every operation as the Python does: no fused multiply-add (GCC contracts only
 * outside ISO C mode, so build with -std=c99 or -ffp-contract=off; clang obeys this). */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

typedef struct {
    double x[4];   /* q1, q2, dq1, dq2 */
    /* parameter-derived constants (plant_model._terms and the gravity coefficients) */
    double a;      /* m1 lc1^2 + m2 (l1^2 + lc2^2) + I1 + I2 */
    double b2;     /* 2.0 * b: m11 = a + 2.0 * b * cos q2 is (a + (2.0 * b) * cos q2) */
    double b;      /* m2 l1 lc2 */
    double d;      /* m2 lc2^2 + I2 = m22 */
    double g1c;    /* (m1 arm + m2 l1) g, arm = lc1 (lc2 if paper_eq50) */
    double g12c;   /* m2 lc2 g */
    double h_max;
    int paper_eq50;
} PlantState;

static void reset(void *state) { memset(state, 0, sizeof(PlantState)); }

/* plant_model.joint_accel with x = (q1, q2, dq1, dq2) and total torque (t1, t2). */
static void accel(const PlantState *s, const double *x, double t1, double t2, double *a1,
                  double *a2) {
    double q1 = x[0], q2 = x[1], dq1 = x[2], dq2 = x[3];
    double c2 = cos(q2);
    double m11 = s->a + s->b2 * c2, m12 = s->d + s->b * c2, m22 = s->d;
    double h = s->b * sin(q2);
    double c12 = s->paper_eq50 ? dq1 : dq1 + dq2;
    double g12 = s->g12c * cos(q1 + q2);
    double g1 = s->g1c * cos(q1) + g12;
    double r1 = t1 + h * dq2 * dq1 + h * c12 * dq2 - g1;
    double r2 = t2 - h * dq1 * dq1 - g12;
    double det = m11 * m22 - m12 * m12;
    *a1 = (m22 * r1 - m12 * r2) / det;
    *a2 = (m11 * r2 - m12 * r1) / det;
}

/* dx/dt = (dq, ddq) at x with the total torque (u1, u2): one RK4 stage, one ME call. */
static void rhs(const PlantState *s, const double *x, double u1, double u2, double *dx) {
    dx[0] = x[2];
    dx[1] = x[3];
    accel(s, x, u1, u2, &dx[2], &dx[3]);
}

static void list4(char *buf, const double *x) {
    char r[4][32];
    /* "[a, b, c, d]" as Python prints list(data) */
    strcpy(buf, "[");
    for (int i = 0; i < 4; i++) {
        if (i) strcat(buf, ", ");
        strcat(buf, ftc_repr(r[i], x[i]));
    }
    strcat(buf, "]");
}

static void check(const double *v, FtcProblems *problems) {
    /* PlantParams.check (every field but g must be finite and > 0; g finite), then
     * Plant.check's h_max and initial state: every problem, not only the first. */
    static const int positive[] = {VR_m1, VR_m2, VR_l1, VR_l2, VR_lc1, VR_lc2, VR_I1, VR_I2};
    char r[32];
    for (size_t i = 0; i < sizeof positive / sizeof positive[0]; i++) {
        double x = v[positive[i]];
        if (!(isfinite(x) && x > 0.0))
            ftc_problem(problems, "parameter %s = %s must be finite and > 0",
                        MODEL_VARS[positive[i]].name, ftc_repr(r, x));
    }
    if (!isfinite(v[VR_g]))
        ftc_problem(problems, "parameter g = %s must be finite", ftc_repr(r, v[VR_g]));
    if (!(isfinite(v[VR_h_max]) && v[VR_h_max] > 0.0))
        ftc_problem(problems, "parameter h_max = %s must be finite and > 0",
                    ftc_repr(r, v[VR_h_max]));
    const double *x0 = v + VR_q0_1;
    if (!(isfinite(x0[0]) && isfinite(x0[1]) && isfinite(x0[2]) && isfinite(x0[3]))) {
        char list[4 * 32 + 16];
        list4(list, x0);
        ftc_problem(problems, "initial state (q0, dq0) is not finite (%s)", list);
    }
}

static FtcStatus initialize(double *v, void *state, double t0, const FtcLog *log) {
    PlantState *s = state;
    (void)t0; (void)log;
    double m1 = v[VR_m1], m2 = v[VR_m2], l1 = v[VR_l1], lc1 = v[VR_lc1], lc2 = v[VR_lc2];
    double I1 = v[VR_I1], I2 = v[VR_I2], g = v[VR_g];
    s->paper_eq50 = v[VR_paper_eq50] != 0.0;
    /* _terms: a = m1 lc1**2 + m2 (l1**2 + lc2**2) + I1 + I2, b = m2 l1 lc2,
     * d = m2 lc2**2 + I2 (x**2 is the correctly rounded x*x) */
    double a = m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2) + I1 + I2;
    s->b = m2 * l1 * lc2;
    s->a = a;
    s->b2 = 2.0 * s->b;
    s->d = m2 * (lc2 * lc2) + I2;
    s->g12c = m2 * lc2 * g;
    s->g1c = (m1 * (s->paper_eq50 ? lc2 : lc1) + m2 * l1) * g;
    s->h_max = v[VR_h_max];
    for (int i = 0; i < 4; i++) s->x[i] = v[VR_q0_1 + i];
    memcpy(v + VR_q_1, s->x, sizeof s->x);
    return FTC_OK;
}

static void outputs(double *v, void *state, double t, int initialized, const FtcLog *log) {
    const PlantState *s = state;
    (void)t; (void)log;
    /* Before initialisation the outputs are the initial state (Plant.update_outputs). */
    if (!initialized)
        memcpy(v + VR_q_1, v + VR_q0_1, 4 * sizeof(double));
    else
        memcpy(v + VR_q_1, s->x, sizeof s->x);
}

static FtcStatus do_step(double *v, void *state, double t, double h, const FtcLog *log) {
    PlantState *s = state;
    char list[4 * 32 + 16], rt[32];
    double u[2] = {v[VR_tau_1] + v[VR_tau_ext_1], v[VR_tau_2] + v[VR_tau_ext_2]};
    if (!(isfinite(u[0]) && isfinite(u[1]))) {
        char r0[32], r1[32];
        ftc_log(log, FTC_ERROR, "Plant at t = %s: input torque tau + tau_ext is not finite "
                "([%s, %s])", ftc_repr(rt, t), ftc_repr(r0, u[0]), ftc_repr(r1, u[1]));
        return FTC_DISCARD;
    }
    double nd = ceil(h / s->h_max - 1e-9);
    if (!(nd < 4503599627370496.0)) { /* Python: math.ceil raises (inf, nan) or never ends */
        char rh[32];
        ftc_log(log, FTC_ERROR, "Plant at t = %s: step size h = %s cannot be split into "
                "substeps of h_max", ftc_repr(rt, t), ftc_repr(rh, h));
        return FTC_DISCARD;
    }
    long n = nd < 1.0 ? 1 : (long)nd;
    double u1 = u[0], u2 = u[1];
    double dt = h / (double)n, hdt = 0.5 * dt, dt6 = dt / 6.0;
    double x[4], xs[4], k1[4], k2[4], k3[4], k4[4];
    memcpy(x, s->x, sizeof x);
    for (long k = 0; k < n; k++) {
        /* the model is autonomous: the substep times t + k dt are not needed */
        rhs(s, x, u1, u2, k1);
        for (int i = 0; i < 4; i++) xs[i] = x[i] + hdt * k1[i];
        rhs(s, xs, u1, u2, k2);
        for (int i = 0; i < 4; i++) xs[i] = x[i] + hdt * k2[i];
        rhs(s, xs, u1, u2, k3);
        for (int i = 0; i < 4; i++) xs[i] = x[i] + dt * k3[i];
        rhs(s, xs, u1, u2, k4);
        for (int i = 0; i < 4; i++)
            x[i] = x[i] + dt6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    if (!(isfinite(x[0]) && isfinite(x[1]) && isfinite(x[2]) && isfinite(x[3]))) {
        list4(list, x);
        ftc_log(log, FTC_ERROR, "Plant at t = %s: state (q, dq) is not finite (%s)",
                ftc_repr(rt, t), list);
        return FTC_DISCARD;
    }
    memcpy(s->x, x, sizeof x);
    memcpy(v + VR_q_1, x, sizeof x);
    return FTC_OK;
}

/* ---- Model Exchange ---------------------------------------------------------------- */

typedef char check_states[N_STATES == 4 && N_EVENT_INDICATORS == 0 ? 1 : -1];

static void get_states(const void *state, double *x) {
    memcpy(x, ((const PlantState *)state)->x, 4 * sizeof(double));
}

static void set_states(void *state, const double *x) {
    memcpy(((PlantState *)state)->x, x, 4 * sizeof(double));
}

static void nominals(const void *state, double *nominal) {
    (void)state;  /* angles and rates of order 1 (rad, rad/s) */
    for (int i = 0; i < 4; i++) nominal[i] = 1.0;
}

static FtcStatus derivatives(const double *v, const void *state, double t, double *dx,
                             const FtcLog *log) {
    const PlantState *s = state;
    double u1 = v[VR_tau_1] + v[VR_tau_ext_1], u2 = v[VR_tau_2] + v[VR_tau_ext_2];
    char rt[32], r0[32], r1[32], list[4 * 32 + 16];
    if (!(isfinite(u1) && isfinite(u2))) {
        ftc_log(log, FTC_ERROR, "Plant at t = %s: input torque tau + tau_ext is not finite "
                "([%s, %s])", ftc_repr(rt, t), ftc_repr(r0, u1), ftc_repr(r1, u2));
        return FTC_DISCARD;
    }
    rhs(s, s->x, u1, u2, dx);
    if (!(isfinite(dx[0]) && isfinite(dx[1]) && isfinite(dx[2]) && isfinite(dx[3]))) {
        list4(list, s->x);
        ftc_log(log, FTC_ERROR, "Plant at t = %s: derivatives are not finite at the state "
                "(q, dq) = %s", ftc_repr(rt, t), list);
        return FTC_DISCARD;
    }
    return FTC_OK;
}

static void indicators(const double *v, const void *state, double t, double *z) {
    (void)v; (void)state; (void)t; (void)z;  /* no state events */
}

static FtcStatus event_update(double *v, void *state, double t, FtcEvent *event,
                              const FtcLog *log) {
    (void)v; (void)state; (void)t; (void)event; (void)log;  /* no discrete states */
    return FTC_OK;
}

static const FtcModelExchange model_exchange = {
    N_STATES, N_EVENT_INDICATORS, ME_STATE_ROWS, get_states, set_states, nominals,
    derivatives, indicators, event_update
};

const FtcModel ftc_model = {
    MODEL_IDENTIFIER_STRING, INSTANTIATION_TOKEN, N_VARS, MODEL_VARS, sizeof(PlantState),
    reset, check, initialize, outputs, do_step, &model_exchange
};
