/* The FMI-version-independent instance shared by the FMI 2.0 and FMI 3.0 front-ends.
 *
 * One FtcInstance wraps the component's FtcModel (ftc_model.h): it owns the variable
 * values, the model's state block, the time, the call-sequence state machine, the lazy
 * outputs, the debug-logging settings and the FMU-state snapshots. A front-end
 * (ftc_fmi2.c, ftc_fmi3.c) only translates FMI types and calls into these functions, so
 * both FMI versions obey the same rules and the same messages. Every function accepts a
 * NULL instance and fails quietly (FTC_ERROR, NaN or nothing): an importer's bug must
 * never crash us.
 *
 * Not part of the model API: component code includes ftc_model.h only.
 */
#ifndef FTC_INSTANCE_H
#define FTC_INSTANCE_H

#include <stddef.h>

#include "ftc_model.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct FtcInstance FtcInstance;
typedef struct FtcSnapshot FtcSnapshot;  /* an FMU state (fmi2FMUstate / fmi3FMUState) */

/* The importer's logger as the front-end sees it. The instance never knows the FMI
 * callback type: it hands every message that passes the debug-logging filter to sink,
 * which casts callback back to the FMI type and calls it. */
typedef struct FtcHost FtcHost;
typedef void (*FtcSink)(const FtcHost *host, FtcStatus status, const char *category,
                        const char *message);
struct FtcHost {
    FtcSink sink;              /* NULL: messages are dropped */
    void (*callback)(void);    /* importer's logger, type-erased */
    void *env;                 /* importer's environment pointer, passed back */
    const char *instance_name; /* the instance's own copy once it exists */
};

/* Bit of an FtcType in the `types` mask of ftc_check_access. */
#define FTC_TYPE_BIT(t) (1u << (unsigned)(t))

typedef enum { FTC_GET, FTC_SET } FtcAccess;

/* ---- life cycle --------------------------------------------------------------- */

/* Unfiltered message to a host that has no instance yet (instantiation failures). */
FTC_PRINTF(3, 4)
void ftc_host_log(const FtcHost *host, FtcStatus status, const char *fmt, ...);

/* How a front-end numbers the variables. FTC_VRS_ROWS (FMI 2): row i of the interface
 * table has value reference i. FTC_VRS_TIME_FIRST (FMI 3, which requires an independent
 * variable): value reference 0 is the read-only Real "time", row i has i + 1 (the layout
 * of ftcosim.fmubuild.build3's model descriptions). All value references passed to the
 * functions below and printed in messages are the front-end's. */
typedef enum { FTC_VRS_ROWS = 0, FTC_VRS_TIME_FIRST = 1 } FtcVrLayout;

/* The interface an instance was made for (FMI 2 fmuType, FMI 3 fmi3Instantiate*). */
typedef enum { FTC_CO_SIMULATION = 0, FTC_MODEL_EXCHANGE = 1 } FtcInterface;

/* A new instance in instantiated state with start values and a reset model state;
 * NULL (after logging why through host) if the model is incomplete, has no Model
 * Exchange side but iface asks for it, or memory is short. logging_on enables every
 * category. host is copied; name is copied. */
FtcInstance *ftc_instance_new(const FtcModel *model, const char *name, int logging_on,
                              const FtcHost *host, FtcVrLayout layout, FtcInterface iface);
void ftc_instance_free(FtcInstance *inst);  /* NULL allowed */

/* The instance's time: the start time, then the end of the last successful step (after
 * a discarded step: that step's communication point). NaN for NULL. */
double ftc_time(const FtcInstance *inst);

/* Logs "<message>" with status Error (always delivered) and returns FTC_ERROR. */
FTC_PRINTF(2, 3)
FtcStatus ftc_error(FtcInstance *inst, const char *fmt, ...);

/* SetDebugLogging over the model description's categories logStatusWarning,
 * logStatusDiscard, logStatusError, logStatusFatal and logAll (which enables every
 * message): on with n = 0 enables all categories, on with n > 0 exactly the listed ones,
 * off with n = 0 none, off with n > 0 disables the listed ones. An unknown category name
 * is an error and changes nothing. Error messages are delivered whatever the setting. */
FtcStatus ftc_set_debug_logging(FtcInstance *inst, const char *fn, int on, size_t n,
                                const char *const categories[]);

/* ---- state machine (fn: the FMI function name, used in messages) -------------- */

/* Start time (FMI 2 SetupExperiment, FMI 3 EnterInitializationMode); instantiated only. */
FtcStatus ftc_set_start_time(FtcInstance *inst, const char *fn, double start,
                             int stop_defined, double stop);
FtcStatus ftc_enter_init(FtcInstance *inst, const char *fn);
/* Checks the parameters (one Error line listing every problem), then initialises. */
FtcStatus ftc_exit_init(FtcInstance *inst, const char *fn);
/* One communication step from t (the master's grid time wins over ours) over h. */
FtcStatus ftc_do_step(FtcInstance *inst, const char *fn, double t, double h);
FtcStatus ftc_terminate(FtcInstance *inst, const char *fn);
FtcStatus ftc_reset(FtcInstance *inst, const char *fn);

/* ---- values --------------------------------------------------------------------- */

/* Whether vr may be read (FTC_GET) or written (FTC_SET) now through an accessor for the
 * FtcTypes in `types` (FTC_TYPE_BIT mask; 0 for a type the model has none of) named
 * type_name in messages. Logs and returns FTC_ERROR if not. Front-ends check every
 * reference of a call before touching any value, so a failed call changes nothing.
 * With FTC_VRS_TIME_FIRST, vr 0 (time) is a Real that can be read, never written. */
FtcStatus ftc_check_access(FtcInstance *inst, const char *fn, unsigned long vr,
                           unsigned types, const char *type_name, FtcAccess access);
/* Value of a checked vr; brings stale outputs up to date first. */
double ftc_get_value(FtcInstance *inst, unsigned long vr);
/* Stores into a checked vr and marks the outputs stale. */
void ftc_set_value(FtcInstance *inst, unsigned long vr, double x);
/* x as an integer within [lo, hi] (NaN -> 0): values are doubles, FMI integers are not. */
long long ftc_to_integer(double x, long long lo, long long hi);

/* ---- FMU states ------------------------------------------------------------------ */

/* *snap == NULL: allocate a new snapshot; else overwrite that one (it must be ours). */
FtcStatus ftc_state_get(FtcInstance *inst, const char *fn, FtcSnapshot **snap);
FtcStatus ftc_state_set(FtcInstance *inst, const char *fn, const FtcSnapshot *snap);
/* Frees *snap (NULL: nothing to do) and sets *snap = NULL. */
FtcStatus ftc_state_free(FtcInstance *inst, const char *fn, FtcSnapshot **snap);
FtcStatus ftc_state_size(FtcInstance *inst, const char *fn, const FtcSnapshot *snap,
                         size_t *size);
FtcStatus ftc_state_serialize(FtcInstance *inst, const char *fn, const FtcSnapshot *snap,
                              unsigned char *buf, size_t size);
/* A new snapshot from a serialized blob, refused if made by another model or format. */
FtcStatus ftc_state_deserialize(FtcInstance *inst, const char *fn, const unsigned char *buf,
                                size_t size, FtcSnapshot **snap);

/* ---- Model Exchange (FTC_MODEL_EXCHANGE instances only; the others get Error) ------
 * Exit of initialisation enters event mode. Continuous states, derivatives and event
 * indicators can be read from initialization mode on (before exit: on a copy,
 * initialised as exit would). Extra value references after the interface table: the
 * states no row holds, der() of every state, then the event indicators; readable,
 * never writable. */

FtcInterface ftc_interface(const FtcInstance *inst);
/* continuous-time mode (or event mode) -> event mode */
FtcStatus ftc_enter_event_mode(FtcInstance *inst, const char *fn);
/* One pass of the event iteration (event mode): the model's event_update at the
 * current time. The models settle in one pass (newDiscreteStatesNeeded = false). */
FtcStatus ftc_update_discrete(FtcInstance *inst, const char *fn, FtcEvent *event);
FtcStatus ftc_enter_continuous(FtcInstance *inst, const char *fn);
FtcStatus ftc_completed_step(FtcInstance *inst, const char *fn);
FtcStatus ftc_set_time(FtcInstance *inst, const char *fn, double t);
/* n must equal the model's number of states (indicators); arrays may be NULL if 0. */
FtcStatus ftc_set_states(FtcInstance *inst, const char *fn, const double *x, size_t n);
FtcStatus ftc_get_states(FtcInstance *inst, const char *fn, double *x, size_t n);
FtcStatus ftc_get_derivatives(FtcInstance *inst, const char *fn, double *dx, size_t n);
FtcStatus ftc_get_indicators(FtcInstance *inst, const char *fn, double *z, size_t n);
FtcStatus ftc_get_nominals(FtcInstance *inst, const char *fn, double *x, size_t n);
size_t ftc_n_states(const FtcInstance *inst);
size_t ftc_n_indicators(const FtcInstance *inst);

#ifdef __cplusplus
}
#endif

#endif /* FTC_INSTANCE_H */
