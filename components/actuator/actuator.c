/* Actuator: smooth saturation with asymmetric dead zone and scheduled faults, the C twin
 * of actuator_model.py (the *_scalar functions) and Actuator.py.
 *
 * Per joint (eq. 11-12):
 *   iota   = k v + k/(2 r) (logcosh(r (vc - zeta_r)) - logcosh(r (vc + zeta_l)))
 *            + 0.5 k (zeta_l - zeta_r),  vc = v clipped to [-zeta_l - 40/r, zeta_r + 40/r]
 *   tau_sd = u_M tanh(iota / u_M),  tau = tau_sd + phi
 * phi from the first active of four fault windows (abrupt, incipient, stuck, float;
 * start inclusive, stop exclusive, both to within EDGE_RTOL). Outputs are computed on
 * read from v and t (direct feedthrough); the torque of a stuck window is latched in
 * do_step, once per communication point. Same operations in the same order as the
 * Python, so both give the same doubles.
 *
 * Model Exchange: no continuous states. The fault schedule is a list of time events
 * (each enabled window's start and stop edge, and the end of an incipient ramp, where
 * phi has a kink); the stuck latch (stuck_window, stuck_tau) is the discrete state,
 * updated at each event by the same latch() do_step calls at each communication point.
 */
#include <math.h>
#include <string.h>

#include "actuator_config.h"

/* Round every operation as the Python does: no fused multiply-add (GCC contracts only
 * outside ISO C mode, so build with -std=c99 or -ffp-contract=off; clang obeys this). */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#define N_WINDOWS 4
#define REACH 40.0          /* actuator_model._REACH */
#define EDGE_RTOL 1e-12     /* actuator_model.EDGE_RTOL */
#define LN2 0.69314718055994530942  /* math.log(2.0) */

enum { KIND_ABRUPT = 1, KIND_INCIPIENT = 2, KIND_STUCK = 3, KIND_FLOAT = 4 };

/* Layout of one window's parameters, from the generated value references. */
enum {
    W_STRIDE = VR_fault_2_start - VR_fault_1_start,
    W_START = 0, W_STOP = VR_fault_1_stop - VR_fault_1_start,
    W_ENABLED = VR_fault_1_enabled - VR_fault_1_start,
    W_KIND = VR_fault_1_kind - VR_fault_1_start, W_RAMP = VR_fault_1_ramp - VR_fault_1_start,
    W_D = VR_fault_1_D_1 - VR_fault_1_start, W_OFFSET = VR_fault_1_offset_1 - VR_fault_1_start,
    W_AMPLITUDE = VR_fault_1_amplitude_1 - VR_fault_1_start,
    W_OMEGA = VR_fault_1_omega_1 - VR_fault_1_start,
    W_PHASE = VR_fault_1_phase_1 - VR_fault_1_start
};
/* compile-time checks of the layout the code relies on */
typedef char check_window_stride[(VR_fault_4_start - VR_fault_1_start == 3 * W_STRIDE &&
                                  VR_fault_4_phase_2 == N_VARS - 1) ? 1 : -1];
typedef char check_joint_pairs[(VR_u_M_2 == VR_u_M_1 + 1 && VR_k_1 == VR_u_M_1 + 2 &&
                                VR_r_1 == VR_u_M_1 + 4 && VR_zeta_l_1 == VR_u_M_1 + 6 &&
                                VR_zeta_r_1 == VR_u_M_1 + 8 && VR_v_2 == VR_v_1 + 1 &&
                                VR_fault_1_D_2 == VR_fault_1_D_1 + 1 &&
                                VR_fault_1_phase_2 == VR_fault_1_phase_1 + 1 &&
                                W_OFFSET == W_D + 2 && W_AMPLITUDE == W_D + 4 &&
                                W_OMEGA == W_D + 6 && W_PHASE == W_D + 8) ? 1 : -1];

typedef struct {
    double u_M, k, r, zeta_l, zeta_r;
    double lo, hi;  /* clip bounds of v: -zeta_l - REACH / r, zeta_r + REACH / r */
    double kr;      /* k / (2 r) */
    double c0;      /* 0.5 k (zeta_l - zeta_r) */
} Joint;

typedef struct {
    double start, stop, ramp, kind;
    double on, off;  /* edges less their tolerance: active for on <= t < off */
    double D[2], offset[2], amplitude[2], omega[2], phase[2];
    int enabled;
} Window;

typedef struct {
    Joint joint[2];
    Window window[N_WINDOWS];
    int stuck_window;       /* FaultState: 1-based window whose torque is latched, 0: none */
    double stuck_tau[2];
    int warned;             /* the init-mode NaN warning was given */
    /* tau_sd of the last v seen after initialisation (a pure function of v) */
    int cached;
    double cache_v[2], cache_tsd[2];
} ActuatorState;

static void reset(void *state) { memset(state, 0, sizeof(ActuatorState)); }

static double edge_less_tol(double edge) {
    /* _at_or_after: t >= edge - EDGE_RTOL * max(1.0, abs(edge)) (Python max keeps 1.0
     * unless abs(edge) > 1.0, so NaN gives 1.0) */
    double a = fabs(edge);
    return edge - EDGE_RTOL * (a > 1.0 ? a : 1.0);
}

/* Actuator._compile: the model objects (and derived constants) from the parameters. */
static void compile(const double *v, ActuatorState *s) {
    for (int j = 0; j < 2; j++) {
        Joint *p = &s->joint[j];
        p->u_M = v[VR_u_M_1 + j];
        p->k = v[VR_k_1 + j];
        p->r = v[VR_r_1 + j];
        p->zeta_l = v[VR_zeta_l_1 + j];
        p->zeta_r = v[VR_zeta_r_1 + j];
        p->lo = -p->zeta_l - REACH / p->r;
        p->hi = p->zeta_r + REACH / p->r;
        p->kr = p->k / (2.0 * p->r);
        p->c0 = 0.5 * p->k * (p->zeta_l - p->zeta_r);
    }
    for (int n = 0; n < N_WINDOWS; n++) {
        const double *w = v + VR_fault_1_start + n * W_STRIDE;
        Window *x = &s->window[n];
        x->start = w[W_START];
        x->stop = w[W_STOP];
        x->ramp = w[W_RAMP];
        x->kind = w[W_KIND];
        x->enabled = w[W_ENABLED] != 0.0;
        x->on = edge_less_tol(x->start);
        x->off = edge_less_tol(x->stop);
        for (int j = 0; j < 2; j++) {
            x->D[j] = w[W_D + j];
            x->offset[j] = w[W_OFFSET + j];
            x->amplitude[j] = w[W_AMPLITUDE + j];
            x->omega[j] = w[W_OMEGA + j];
            x->phase[j] = w[W_PHASE + j];
        }
    }
}

static double logcosh(double x) {
    double ax = fabs(x);
    return ax + log1p(exp(-2.0 * ax)) - LN2;
}

/* tau_sd_scalar (iota_scalar inlined); min/max in Python's order (NaN v stays NaN). */
static double tau_sd(const Joint *p, double v) {
    double vc = v;
    if (p->lo > vc) vc = p->lo;
    if (p->hi < vc) vc = p->hi;
    double iota = p->k * v + p->kr * (logcosh(p->r * (vc - p->zeta_r)) -
                                      logcosh(p->r * (vc + p->zeta_l))) + p->c0;
    return p->u_M * tanh(iota / p->u_M);
}

/* Index (1-based) of the first active window at t, 0 if none. */
static int active_window(const ActuatorState *s, double t) {
    for (int n = 0; n < N_WINDOWS; n++) {
        const Window *w = &s->window[n];
        if (w->enabled && t >= w->on && !(t >= w->off)) return n + 1;
    }
    return 0;
}

/* fault_torque_scalar with latch = False (what the outputs show): phi and the window. */
static int fault_torque(const ActuatorState *s, double t, const double *tsd, double *phi) {
    int n = active_window(s, t);
    if (n == 0) {
        phi[0] = phi[1] = 0.0;
        return 0;
    }
    const Window *w = &s->window[n - 1];
    if (w->kind == KIND_FLOAT) {
        phi[0] = -tsd[0];
        phi[1] = -tsd[1];
    } else if (w->kind == KIND_STUCK) {
        if (s->stuck_window != n) {
            phi[0] = phi[1] = 0.0;
        } else {
            phi[0] = s->stuck_tau[0] - tsd[0];
            phi[1] = s->stuck_tau[1] - tsd[1];
        }
    } else {
        double sc = 1.0;
        if (w->kind == KIND_INCIPIENT) {
            /* min(1.0, max(0.0, (t - start) / ramp)) with Python's NaN handling */
            double x = (t - w->start) / w->ramp;
            sc = x > 0.0 ? x : 0.0;
            sc = sc < 1.0 ? sc : 1.0;
        }
        for (int j = 0; j < 2; j++)
            phi[j] = sc * (-w->D[j] * tsd[j] + w->offset[j] +
                           w->amplitude[j] * cos(w->omega[j] * t + w->phase[j]));
    }
    return n;
}

/* The exception Actuator._evaluate raises in initialisation mode, or NULL: Python float
 * division by zero (r, u_M, or the ramp of an active incipient window) and math.cos of
 * an infinite argument, in evaluation order. */
static const char *python_failure(const ActuatorState *s, double t) {
    for (int j = 0; j < 2; j++)
        if (s->joint[j].r == 0.0 || s->joint[j].u_M == 0.0) return "float division by zero";
    int n = active_window(s, t);
    if (n == 0) return NULL;
    const Window *w = &s->window[n - 1];
    if (w->kind == KIND_FLOAT || w->kind == KIND_STUCK) return NULL;
    if (w->kind == KIND_INCIPIENT && w->ramp == 0.0) return "float division by zero";
    for (int j = 0; j < 2; j++)
        if (isinf(w->omega[j] * t + w->phase[j])) return "math domain error";
    return NULL;
}

static void tau_sd_both(ActuatorState *s, const double *v, double *tsd) {
    if (s->cached && memcmp(s->cache_v, v, sizeof s->cache_v) == 0) {
        tsd[0] = s->cache_tsd[0];
        tsd[1] = s->cache_tsd[1];
        return;
    }
    tsd[0] = tau_sd(&s->joint[0], v[0]);
    tsd[1] = tau_sd(&s->joint[1], v[1]);
    memcpy(s->cache_v, v, sizeof s->cache_v);
    memcpy(s->cache_tsd, tsd, sizeof s->cache_tsd);
    s->cached = 1;
}

static void outputs(double *v, void *state, double t, int initialized, const FtcLog *log) {
    ActuatorState *s = state;
    double tsd[2], phi[2];
    if (!initialized) {
        /* parameters may still change and are unchecked: rebuild, and give NaN outputs
         * where the Python would raise */
        compile(v, s);
        s->cached = 0;
        const char *failure = python_failure(s, t);
        if (failure) {
            for (int i = VR_tau_sd_1; i <= VR_phi_2; i++) v[i] = NAN;
            v[VR_fault_active] = 0.0;
            if (!s->warned) {
                s->warned = 1;
                ftc_log(log, FTC_WARNING, "Actuator: outputs are NaN until the parameters "
                        "are valid (%s)", failure);
            }
            return;
        }
        tsd[0] = tau_sd(&s->joint[0], v[VR_v_1]);
        tsd[1] = tau_sd(&s->joint[1], v[VR_v_2]);
    } else {
        tau_sd_both(s, v + VR_v_1, tsd);
    }
    int n = fault_torque(s, t, tsd, phi);
    v[VR_tau_sd_1] = tsd[0];
    v[VR_tau_sd_2] = tsd[1];
    v[VR_tau_1] = tsd[0] + phi[0];
    v[VR_tau_2] = tsd[1] + phi[1];
    v[VR_phi_1] = phi[0];
    v[VR_phi_2] = phi[1];
    v[VR_fault_active] = (double)n;
}

static void check(const double *v, FtcProblems *problems) {
    static const char *const names[] = {"u_M", "k", "r", "zeta_l", "zeta_r"};
    static const char *const joint_fields[] = {"D", "offset", "amplitude", "omega", "phase"};
    char r1[32], r2[32], r3[32];
    /* ActuatorParams.problems */
    for (int p = 0; p < 5; p++) {
        int strict = p < 3;
        for (int j = 0; j < 2; j++) {
            double x = v[VR_u_M_1 + 2 * p + j];
            if (!(isfinite(x) && (strict ? x > 0.0 : x >= 0.0)))
                ftc_problem(problems, "parameter %s[%d] = %s must be finite and %s", names[p],
                            j + 1, ftc_repr(r1, x), strict ? "> 0" : ">= 0");
        }
    }
    /* check_schedule: per enabled window, then overlaps of every pair */
    ActuatorState s;
    compile(v, &s);
    for (int n = 1; n <= N_WINDOWS; n++) {
        const Window *w = &s.window[n - 1];
        const double *raw = v + VR_fault_1_start + (n - 1) * W_STRIDE;
        if (!w->enabled) continue;
        if (!isfinite(w->start))
            ftc_problem(problems, "fault[%d].start = %s must be finite", n, ftc_repr(r1, w->start));
        if (!isfinite(w->stop))
            ftc_problem(problems, "fault[%d].stop = %s must be finite", n, ftc_repr(r1, w->stop));
        if (!isfinite(w->ramp))
            ftc_problem(problems, "fault[%d].ramp = %s must be finite", n, ftc_repr(r1, w->ramp));
        if (w->stop < w->start)
            ftc_problem(problems, "fault[%d].stop = %s is before fault[%d].start = %s", n,
                        ftc_repr(r1, w->stop), n, ftc_repr(r2, w->start));
        for (int j = 0; j < 2; j++)
            if (!(0.0 <= w->D[j] && w->D[j] <= 1.0))
                ftc_problem(problems, "fault[%d].D[%d] = %s must be in [0, 1]", n, j + 1,
                            ftc_repr(r1, w->D[j]));
        for (int f = 1; f < 5; f++)
            for (int j = 0; j < 2; j++) {
                double x = raw[W_D + 2 * f + j];
                if (!isfinite(x))
                    ftc_problem(problems, "fault[%d].%s[%d] = %s must be finite", n,
                                joint_fields[f], j + 1, ftc_repr(r1, x));
            }
        double kind = w->kind;
        if (!(kind == KIND_ABRUPT || kind == KIND_INCIPIENT || kind == KIND_STUCK ||
              kind == KIND_FLOAT))
            ftc_problem(problems, "fault[%d].kind = %.0f must be one of abrupt, incipient, "
                        "stuck, float", n, kind + 0.0);
        if (kind == KIND_INCIPIENT && !(w->ramp > 0.0))
            ftc_problem(problems, "fault[%d].ramp = %s must be > 0 for an incipient fault", n,
                        ftc_repr(r1, w->ramp));
    }
    /* _overlaps: enabled windows with stop > start, sorted by (start, stop, n) */
    int live[N_WINDOWS], m = 0;
    for (int n = 0; n < N_WINDOWS; n++) {
        const Window *w = &s.window[n];
        if (!(w->enabled && w->stop > w->start)) continue;
        int i = m++;
        while (i > 0) {  /* insertion; equal (start, stop) keep index order */
            const Window *u = &s.window[live[i - 1]];
            if (u->start < w->start || (u->start == w->start && u->stop <= w->stop)) break;
            live[i] = live[i - 1];
            i--;
        }
        live[i] = n;
    }
    for (int a = 0; a < m; a++) {
        const Window *w1 = &s.window[live[a]];
        for (int b = a + 1; b < m; b++) {
            const Window *w2 = &s.window[live[b]];
            if (w2->start < w1->stop)
                ftc_problem(problems, "fault[%d] [%s, %s) overlaps fault[%d] starting at %s "
                            "(enabled windows must not overlap)", live[a] + 1,
                            ftc_repr(r1, w1->start), ftc_repr(r2, w1->stop), live[b] + 1,
                            ftc_repr(r3, w2->start));
        }
    }
}

static FtcStatus initialize(double *v, void *state, double t0, const FtcLog *log) {
    ActuatorState *s = state;
    (void)t0; (void)log;
    compile(v, s);
    s->cached = 0;
    return FTC_OK;
}

/* Whether v is finite; if not, says so (the step or event cannot use it). */
static int input_ok(const double *v, double t, const FtcLog *log) {
    char rt[32], r1[32], r2[32];
    if (isfinite(v[VR_v_1]) && isfinite(v[VR_v_2])) return 1;
    ftc_log(log, FTC_ERROR, "Actuator at t = %s: input v is not finite ([%s, %s])",
            ftc_repr(rt, t), ftc_repr(r1, v[VR_v_1]), ftc_repr(r2, v[VR_v_2]));
    return 0;
}

/* fault_torque_scalar(t, tau_sd, ..., latch=True): only the latch matters here */
static void latch(ActuatorState *s, const double *v, double t) {
    double tsd[2];
    int n = active_window(s, t);
    if (n == 0) {
        s->stuck_window = 0;
    } else if (s->window[n - 1].kind == KIND_STUCK && s->stuck_window != n) {
        tau_sd_both(s, v + VR_v_1, tsd);
        s->stuck_window = n;
        s->stuck_tau[0] = tsd[0];
        s->stuck_tau[1] = tsd[1];
    }
}

static FtcStatus do_step(double *v, void *state, double t, double h, const FtcLog *log) {
    (void)h;
    if (!input_ok(v, t, log)) return FTC_DISCARD;
    latch(state, v, t);
    return FTC_OK;
}

/* ---- Model Exchange ---------------------------------------------------------------- */

typedef char check_states[N_STATES == 0 && N_EVENT_INDICATORS == 0 ? 1 : -1];

/* The first schedule edge after t: a window's on or off edge (active for on <= t < off),
 * or the end of an incipient ramp (start + ramp); 0 if none is left. */
static int next_edge(const ActuatorState *s, double t, double *next) {
    int found = 0;
    for (int n = 0; n < N_WINDOWS; n++) {
        const Window *w = &s->window[n];
        double edges[3] = {w->on, w->off, w->kind == KIND_INCIPIENT ? w->start + w->ramp : NAN};
        if (!w->enabled) continue;
        for (int e = 0; e < 3; e++)
            if (edges[e] > t && (!found || edges[e] < *next)) {  /* NaN never > t */
                *next = edges[e];
                found = 1;
            }
    }
    return found;
}

static FtcStatus event_update(double *v, void *state, double t, FtcEvent *event,
                              const FtcLog *log) {
    ActuatorState *s = state;
    if (!input_ok(v, t, log)) return FTC_ERROR;  /* a NaN latched would stay for good */
    latch(s, v, t);
    event->next_defined = next_edge(s, t, &event->next_time);
    return FTC_OK;
}

static void no_states(const void *state, double *x) { (void)state; (void)x; }

static void set_no_states(void *state, const double *x) { (void)state; (void)x; }

static FtcStatus no_derivatives(const double *v, const void *state, double t, double *dx,
                                const FtcLog *log) {
    (void)v; (void)state; (void)t; (void)dx; (void)log;
    return FTC_OK;
}

static void no_indicators(const double *v, const void *state, double t, double *z) {
    (void)v; (void)state; (void)t; (void)z;
}

static const FtcModelExchange model_exchange = {
    N_STATES, N_EVENT_INDICATORS, ME_STATE_ROWS, no_states, set_no_states, no_states,
    no_derivatives, no_indicators, event_update
};

const FtcModel ftc_model = {
    MODEL_IDENTIFIER_STRING, INSTANTIATION_TOKEN, N_VARS, MODEL_VARS, sizeof(ActuatorState),
    reset, check, initialize, outputs, do_step, &model_exchange
};
