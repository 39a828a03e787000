/* Reference: yd_i = offset_i + amp_i sin(omega_i t + phase_i) with analytic derivatives,
 * the C twin of reference_model.reference_scalar / Reference.py.
 *
 * No inputs and no continuous state: the outputs are a function of the communication
 * time t only, computed on read; do_step has nothing to integrate. Model Exchange: no
 * continuous states, no event indicators, no time events. Same operations in the
 * same order as the Python (dyd = (amp omega) cos, ddyd = ((-amp) omega) omega sin), so
 * both give the same doubles.
 */
#include <math.h>
#include <string.h>

#include "reference_config.h"

/* Round every operation as the Python does: no fused multiply-add (GCC contracts only
 * outside ISO C mode, so build with -std=c99 or -ffp-contract=off; clang obeys this). */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

typedef struct {
    double amp[2], omega[2], phase[2], offset[2];
    double aw[2];    /* amp * omega */
    double naww[2];  /* -amp * omega * omega */
    int warned;      /* the init-mode NaN warning was given */
} ReferenceState;

typedef char check_layout[(VR_amp_2 == VR_amp_1 + 1 && VR_omega_1 == VR_amp_1 + 2 &&
                           VR_phase_1 == VR_amp_1 + 4 && VR_offset_1 == VR_amp_1 + 6 &&
                           VR_dyd_1 == VR_yd_1 + 2 && VR_ddyd_1 == VR_yd_1 + 4) ? 1 : -1];

static void reset(void *state) { memset(state, 0, sizeof(ReferenceState)); }

static void compile(const double *v, ReferenceState *s) {
    for (int j = 0; j < 2; j++) {
        double a = v[VR_amp_1 + j], w = v[VR_omega_1 + j];
        s->amp[j] = a;
        s->omega[j] = w;
        s->phase[j] = v[VR_phase_1 + j];
        s->offset[j] = v[VR_offset_1 + j];
        s->aw[j] = a * w;
        s->naww[j] = -a * w * w;
    }
}

static void check(const double *v, FtcProblems *problems) {
    /* ReferenceParams.problems: every non-finite parameter, in field order */
    static const char *const names[] = {"amp", "omega", "phase", "offset"};
    char r[32];
    for (int p = 0; p < 4; p++)
        for (int j = 0; j < 2; j++) {
            double x = v[VR_amp_1 + 2 * p + j];
            if (!isfinite(x))
                ftc_problem(problems, "parameter %s[%d] = %s must be finite", names[p], j + 1,
                            ftc_repr(r, x));
        }
}

static FtcStatus initialize(double *v, void *state, double t0, const FtcLog *log) {
    (void)t0; (void)log;
    compile(v, state);
    return FTC_OK;
}

static void outputs(double *v, void *state, double t, int initialized, const FtcLog *log) {
    ReferenceState *s = state;
    double arg[2];
    if (!initialized) {
        /* parameters may still change and are unchecked; Python's math.sin raises on an
         * infinite argument (NaN passes through): then NaN outputs and one warning */
        compile(v, s);
        for (int j = 0; j < 2; j++) {
            arg[j] = s->omega[j] * t + s->phase[j];
            if (isinf(arg[j])) {
                for (int i = VR_yd_1; i <= VR_ddyd_2; i++) v[i] = NAN;
                if (!s->warned) {
                    s->warned = 1;
                    ftc_log(log, FTC_WARNING, "Reference: outputs are NaN until the "
                            "parameters are valid (math domain error)");
                }
                return;
            }
        }
    }
    for (int j = 0; j < 2; j++) {
        double x = s->omega[j] * t + s->phase[j];
        double sn = sin(x), cs = cos(x);
        v[VR_yd_1 + j] = s->offset[j] + s->amp[j] * sn;
        v[VR_dyd_1 + j] = s->aw[j] * cs;
        v[VR_ddyd_1 + j] = s->naww[j] * sn;
    }
}

static FtcStatus do_step(double *v, void *state, double t, double h, const FtcLog *log) {
    (void)v; (void)state; (void)t; (void)h; (void)log;
    return FTC_OK;  /* nothing to integrate: the host advances the time */
}

/* ---- Model Exchange: a function of time, no states and no events --------------------- */

typedef char check_states[N_STATES == 0 && N_EVENT_INDICATORS == 0 ? 1 : -1];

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

static FtcStatus no_event(double *v, void *state, double t, FtcEvent *event,
                          const FtcLog *log) {
    (void)v; (void)state; (void)t; (void)event; (void)log;
    return FTC_OK;
}

static const FtcModelExchange model_exchange = {
    N_STATES, N_EVENT_INDICATORS, ME_STATE_ROWS, no_states, set_no_states, no_states,
    no_derivatives, no_indicators, no_event
};

const FtcModel ftc_model = {
    MODEL_IDENTIFIER_STRING, INSTANTIATION_TOKEN, N_VARS, MODEL_VARS, sizeof(ReferenceState),
    reset, check, initialize, outputs, do_step, &model_exchange
};
