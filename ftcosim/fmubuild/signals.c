/* Signals: a scenario's signal sources (constant, sine, step, ramp, table) as the outputs
 * of a native FMU, on the shared C FMI layer (components/native/ftc_model.h).
 *
 * The sources come from signals_data.h, which ftcosim.fmubuild.nativesignals writes from
 * the scenario; this file is the same for every scenario. Output i is f_i(t) at the
 * communication time with the formulas of ftcosim.master.signals, operation for
 * operation (the table as numpy.interp does it), so a master sampling its own sources and
 * one stepping this FMU see the same doubles. No inputs, no state but the time grid.
 */
#include <math.h>

#include "signals_config.h"
#include "signals_data.h"

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

typedef struct {
    double t0;       /* start time */
    double h;        /* last step size, 0 before the first step */
} SignalsState;

typedef char check_outputs[N_SIGNALS == N_VARS ? 1 : -1];

static void reset(void *state) {
    SignalsState *s = state;
    s->t0 = 0.0;
    s->h = 0.0;
}

static void check(const double *v, FtcProblems *problems) {
    (void)v; (void)problems;  /* no parameters */
}

static FtcStatus initialize(double *v, void *state, double t0, const FtcLog *log) {
    SignalsState *s = state;
    (void)v; (void)log;
    s->t0 = t0;
    return FTC_OK;
}

/* The host's time after a step is t_k + h; the master's grid is t0 + k*h. They can differ
 * in the last bit, which matters for a step switching exactly on a grid point: snap. */
static double grid_time(const SignalsState *s, double t) {
    double k, g;
    if (!(s->h > 0.0)) return t;
    k = nearbyint((t - s->t0) / s->h);
    g = s->t0 + k * s->h;
    return fabs(g - t) <= 1e-9 * s->h ? g : t;
}

#if N_TABLE_POINTS > 0
/* numpy.interp on one point: end values held, exact at a knot, else slope * dx + y. */
static double interp(double t, const double *x, const double *y, int n) {
    int lo = 0, hi = n - 1;
    if (!(t >= x[0])) return y[0];
    if (t >= x[n - 1]) return y[n - 1];
    while (hi - lo > 1) {  /* x[lo] <= t < x[hi] */
        int mid = lo + (hi - lo) / 2;
        if (x[mid] <= t) lo = mid; else hi = mid;
    }
    if (x[lo] == t) return y[lo];
    return (y[lo + 1] - y[lo]) / (x[lo + 1] - x[lo]) * (t - x[lo]) + y[lo];
}
#endif

static double value(const SignalSpec *p, double t) {
    switch (p->kind) {
    case SIG_CONSTANT: return p->a;
    case SIG_SINE: return p->d + p->a * sin(p->b * t + p->c);          /* offset + amp sin */
    case SIG_STEP: return t >= p->a ? p->b : p->c;                      /* time, after, before */
    case SIG_RAMP: return p->c + p->a * (fmin(fmax(t, p->b), p->d) - p->b);
#if N_TABLE_POINTS > 0
    default: return interp(t, TABLE_X + p->first, TABLE_Y + p->first, p->count);
#else
    default: return NAN;  /* no table in this FMU */
#endif
    }
}

static void outputs(double *v, void *state, double t, int initialized, const FtcLog *log) {
    const SignalsState *s = state;
    double tg = grid_time(s, t);
    (void)initialized; (void)log;
    for (int i = 0; i < N_SIGNALS; i++) v[i] = value(&SIGNALS[i], tg);
}

static FtcStatus do_step(double *v, void *state, double t, double h, const FtcLog *log) {
    SignalsState *s = state;
    (void)v; (void)t; (void)log;
    s->h = h;  /* the host advances the time; outputs are computed on read */
    return FTC_OK;
}

const FtcModel ftc_model = {
    .identifier = MODEL_IDENTIFIER_STRING, .token = INSTANTIATION_TOKEN, .n_vars = N_VARS,
    .vars = MODEL_VARS, .state_size = sizeof(SignalsState), .reset = reset, .check = check,
    .initialize = initialize, .outputs = outputs, .do_step = do_step
};
