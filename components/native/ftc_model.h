/* What a component model implements, and all it knows of its host.
 *
 * The model code (components/<name>/<name>.c) knows nothing of FMI: it sees its
 * variables as one array of doubles indexed by value reference (Integer, Boolean and
 * Enumeration values are stored exactly as doubles), a block of plain internal state
 * (no pointers: the host saves and restores FMU states by copying it), and a logger.
 * The FMI 2.0 and FMI 3.0 front-ends (ftc_fmi2.c, ftc_fmi3.c, over ftc_instance.c)
 * implement the API, the call-sequence state machine, lazy outputs and FMU states on
 * top of the one FtcModel a component defines.
 *
 * Each component's value-reference enum and variable table come from a header that
 * the build generates from its interface table (<name>_config.h, see
 * ftcosim/fmubuild/cconfig.py): the interface table stays the single source.
 */
#ifndef FTC_MODEL_H
#define FTC_MODEL_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Severity of a log message and result of a model function. DISCARD: the step was
 * not taken (bad input or state), the instance stays usable. ERROR: the call failed. */
typedef enum { FTC_OK = 0, FTC_WARNING = 1, FTC_DISCARD = 2, FTC_ERROR = 3 } FtcStatus;

typedef enum { FTC_REAL, FTC_INTEGER, FTC_BOOLEAN, FTC_ENUMERATION } FtcType;
typedef enum { FTC_PARAMETER, FTC_INPUT, FTC_OUTPUT } FtcCausality;

/* One row of the interface table (value reference = row index). */
typedef struct {
    const char *name;      /* FMI name, e.g. "fault[2].D[1]" */
    FtcType type;
    FtcCausality causality;
    double start;          /* start value; 0 for outputs */
} FtcVar;

/* printf-format checking of the helpers below. mingw-w64 in C99 mode formats with its
 * own C99 printf (%zu included), so it is checked against that dialect, not msvcrt's. */
#if defined(__MINGW32__)
#define FTC_PRINTF(fmt, args) __attribute__((format(gnu_printf, fmt, args)))
#elif defined(__GNUC__)
#define FTC_PRINTF(fmt, args) __attribute__((format(printf, fmt, args)))
#else
#define FTC_PRINTF(fmt, args)
#endif

/* Where log messages go; the host supplies it. */
typedef struct {
    void (*emit)(void *env, FtcStatus level, const char *message);
    void *env;
} FtcLog;

/* printf-style message to the host's logger (implemented by the host). */
FTC_PRINTF(3, 4)
void ftc_log(const FtcLog *log, FtcStatus level, const char *fmt, ...);

/* Parameter problems collected by a model's check: one entry per broken rule. */
typedef struct {
    int count;
    size_t len;
    char text[4096];       /* "problem; problem; ..." (truncated with "..." if full) */
} FtcProblems;

FTC_PRINTF(2, 3)
void ftc_problem(FtcProblems *p, const char *fmt, ...);

/* Shortest text that reads back as the same double (like Python's repr: 0.001, 2.0,
 * nan, inf); writes into buf (at least 32 bytes) and returns it. */
const char *ftc_repr(char *buf, double x);

/* What a time or state event changed, reported by FtcModelExchange.event_update. */
typedef struct {
    int states_changed;    /* the continuous states were re-initialised (a jump) */
    int next_defined;      /* a time event is due at next_time */
    double next_time;
} FtcEvent;

/* The Model Exchange side of a model (FtcModel.me; NULL: Co-Simulation only). The
 * continuous states x are n_states doubles the model keeps in its state block; the
 * model's do_step integrates the same derivatives function, so an ME importer's solver
 * and the CS step solve the same ODE. Call order, enforced by the host:
 *   initialize (exit of initialisation mode, as for CS), then event_update at t0
 *   { set_states / derivatives / indicators at any t the solver chooses (no side
 *     effects: the solver may go back); event_update at time and state events } ...
 */
typedef struct {
    int n_states;
    int n_indicators;
    /* Interface-table row that holds continuous state i, or -1: the host exposes it as
     * an extra local variable (value references after the table: generated, see
     * ftcosim/fmubuild/me_description.py). */
    const int *state_rows;
    void (*get_states)(const void *state, double *x);
    void (*set_states)(void *state, const double *x);
    /* Typical magnitudes of the states (the solver's error weights). */
    void (*nominals)(const void *state, double *nominal);
    /* dx = f(t, x, inputs of v). FTC_DISCARD (after logging why) for a state or input
     * it cannot evaluate: the solver retries with a shorter step. */
    FtcStatus (*derivatives)(const double *v, const void *state, double t, double *dx,
                             const FtcLog *log);
    /* z: n_indicators values whose sign changes mark the state events. */
    void (*indicators)(const double *v, const void *state, double t, double *z);
    /* The discrete states at an event at t (time, state or step event, and at t0):
     * update them, say whether x jumped and when the next time event is due. */
    FtcStatus (*event_update)(double *v, void *state, double t, FtcEvent *event,
                              const FtcLog *log);
} FtcModelExchange;

/* A component model: its interface, the size of its internal state and its functions.
 * v is the array of every variable (n_vars entries, by value reference); state points
 * to state_size bytes of plain data. Calling order, enforced by the host:
 *   reset (at instantiation and fmi*Reset; v already holds the start values)
 *   [outputs(initialized = 0) any number of times while parameters/inputs are set]
 *   check; initialize (at exit of initialisation mode; check found no problem)
 *   { outputs(initialized = 1) when an output is read and inputs or the step changed
 *     them; do_step } ...
 */
typedef struct {
    const char *identifier;        /* modelIdentifier */
    const char *token;             /* GUID / instantiationToken */
    int n_vars;
    const FtcVar *vars;
    size_t state_size;
    void (*reset)(void *state);
    /* Every rule the parameters break, added with ftc_problem (host reports them all). */
    void (*check)(const double *v, FtcProblems *problems);
    /* State at the start time t0 from the (checked) parameters and the inputs. */
    FtcStatus (*initialize)(double *v, void *state, double t0, const FtcLog *log);
    /* Write the outputs of the current inputs, state and time t. initialized = 0 in
     * initialisation mode, where parameters may still be invalid (then NaN outputs and
     * a warning once, never a failure). */
    void (*outputs)(double *v, void *state, double t, int initialized, const FtcLog *log);
    /* Advance from t over h > 0 (inputs held). FTC_DISCARD after logging the reason
     * with FTC_ERROR level leaves v and state as they were before the call. */
    FtcStatus (*do_step)(double *v, void *state, double t, double h, const FtcLog *log);
    const FtcModelExchange *me;    /* NULL: the model has no Model Exchange interface */
} FtcModel;

/* Each component defines exactly one (in its <name>.c). */
extern const FtcModel ftc_model;

#ifdef __cplusplus
}
#endif

#endif /* FTC_MODEL_H */
