/* The FMI-version-independent instance: see ftc_instance.h and README.md. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ftc_instance.h"

/* Long enough for "<Identifier>: N invalid parameter(s): " plus a full FtcProblems text,
 * so the one line listing every parameter problem is never cut. */
#define LOG_MAX 8192

/* Debug-logging categories, in the order of CATEGORY_NAMES. */
enum { CAT_WARNING, CAT_DISCARD, CAT_ERROR, CAT_FATAL, CAT_ALL, N_CATEGORIES };
#define CAT_BIT(c) (1u << (unsigned)(c))
#define ALL_CATEGORIES ((1u << N_CATEGORIES) - 1u)

/* Call-sequence states. The numeric values are stored in FMU-state blobs:
 * never renumber (or bump SNAP_VERSION). */
typedef enum {
    FTC_MODE_INSTANTIATED = 0,
    FTC_MODE_INIT = 1,        /* initialization mode */
    FTC_MODE_STEP = 2,        /* step mode (FMI 2: slaveInitialized) */
    FTC_MODE_TERMINATED = 3,
    FTC_MODE_ERROR = 4,       /* a call failed: only get, reset and free remain */
    FTC_MODE_EVENT = 5,       /* Model Exchange: event mode */
    FTC_MODE_CONTINUOUS = 6   /* Model Exchange: continuous-time mode */
} FtcMode;

#define MODE_BIT(m) (1u << (unsigned)(m))
#define ME_MODES (MODE_BIT(FTC_MODE_EVENT) | MODE_BIT(FTC_MODE_CONTINUOUS))
#define SNAPSHOT_MODES (MODE_BIT(FTC_MODE_INSTANTIATED) | MODE_BIT(FTC_MODE_INIT) | \
                        MODE_BIT(FTC_MODE_STEP) | MODE_BIT(FTC_MODE_TERMINATED) | ME_MODES)
/* after initialisation: where the model state is the one its functions advanced */
#define RUNNING_MODES (MODE_BIT(FTC_MODE_STEP) | MODE_BIT(FTC_MODE_TERMINATED) | ME_MODES)

static const char *const CATEGORY_NAMES[N_CATEGORIES] = {
    "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll"};

static const char *const MODE_NAMES[] = {
    "instantiated state", "initialization mode", "step mode", "terminated state",
    "error state", "event mode", "continuous-time mode"};

static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean", "Enumeration"};

struct FtcInstance {
    const FtcModel *model;
    char *name;
    FtcHost host;
    FtcLog log;            /* what the model logs through: filtered by `categories` */
    unsigned categories;   /* CAT_BIT set of enabled debug-logging categories */
    FtcMode mode;
    int initialized;       /* model->initialize succeeded since the last reset */
    int stale;             /* outputs do not reflect the current inputs, state and time */
    double time;
    double start_time;
    double *values;        /* n_vars values by interface-table row */
    unsigned char *state;  /* state_size bytes of model state */
    unsigned long first;   /* value reference of row 0: 1 if vr 0 is time, else 0 */
    FtcSnapshot *snapshots; /* live FMU states: FreeInstance frees those left over */
    FtcInterface iface;
    /* Model Exchange: scratch for the state vectors, and a copy of values and state on
     * which initialisation mode evaluates what exit of initialisation would give */
    double *xbuf;          /* n_states + n_indicators doubles */
    double *tentative_values;
    unsigned char *tentative_state;
};

/* ---- logging -------------------------------------------------------------------- */

static FtcStatus clamp_status(FtcStatus s) {
    /* a model passing an out-of-range level still gets heard, as an error */
    return s >= FTC_OK && s <= FTC_ERROR ? s : FTC_ERROR;
}

static int category_of(FtcStatus s) {
    switch (s) {
    case FTC_WARNING: return CAT_WARNING;
    case FTC_DISCARD: return CAT_DISCARD;
    case FTC_ERROR: return CAT_ERROR;
    default: return CAT_ALL;
    }
}

static int enabled(const FtcInstance *inst, FtcStatus s) {
    /* Policy: an importer must always learn why a call failed, logging on or off. */
    if (s == FTC_ERROR) return 1;
    return (inst->categories & (CAT_BIT(category_of(s)) | CAT_BIT(CAT_ALL))) != 0;
}

static void deliver(const FtcHost *host, FtcStatus s, const char *message) {
    if (host != NULL && host->sink != NULL)
        host->sink(host, s, CATEGORY_NAMES[category_of(s)], message);
}

static void emit_filtered(void *env, FtcStatus level, const char *message) {
    FtcInstance *inst = env;
    FtcStatus s = clamp_status(level);
    if (inst != NULL && enabled(inst, s)) deliver(&inst->host, s, message);
}

static void format_message(char *buf, size_t size, const char *fmt, va_list ap) {
    int n = vsnprintf(buf, size, fmt, ap);
    if (n < 0) {
        snprintf(buf, size, "(log message could not be formatted: \"%.200s\")", fmt);
    } else if ((size_t)n >= size) {
        memcpy(buf + size - 4, "...", 4);  /* show the reader the text was cut */
    }
}

static void log_v(const FtcLog *log, FtcStatus level, const char *fmt, va_list ap) {
    char buf[LOG_MAX];
    if (log == NULL || log->emit == NULL || fmt == NULL) return;
    /* Skip formatting a message our own filter would drop (models may log every step). */
    if (log->emit == emit_filtered && log->env != NULL &&
        !enabled((const FtcInstance *)log->env, clamp_status(level)))
        return;
    format_message(buf, sizeof buf, fmt, ap);
    log->emit(log->env, level, buf);
}

void ftc_log(const FtcLog *log, FtcStatus level, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    log_v(log, level, fmt, ap);
    va_end(ap);
}

FtcStatus ftc_error(FtcInstance *inst, const char *fmt, ...) {
    va_list ap;
    if (inst == NULL) return FTC_ERROR;
    va_start(ap, fmt);
    log_v(&inst->log, FTC_ERROR, fmt, ap);
    va_end(ap);
    return FTC_ERROR;
}

void ftc_host_log(const FtcHost *host, FtcStatus status, const char *fmt, ...) {
    char buf[LOG_MAX];
    va_list ap;
    if (host == NULL || host->sink == NULL || fmt == NULL) return;
    va_start(ap, fmt);
    format_message(buf, sizeof buf, fmt, ap);
    va_end(ap);
    deliver(host, clamp_status(status), buf);
}

static int category_index(const char *name) {
    for (int i = 0; name != NULL && i < N_CATEGORIES; i++)
        if (strcmp(name, CATEGORY_NAMES[i]) == 0) return i;
    return -1;
}

FtcStatus ftc_set_debug_logging(FtcInstance *inst, const char *fn, int on, size_t n,
                                const char *const categories[]) {
    unsigned listed = n == 0 ? ALL_CATEGORIES : 0u;
    if (inst == NULL) return FTC_ERROR;
    if (n > 0 && categories == NULL)
        return ftc_error(inst, "%s: categories is NULL but nCategories = %zu", fn, n);
    for (size_t i = 0; i < n; i++) {
        int c = category_index(categories[i]);
        if (c < 0)
            return ftc_error(inst, "%s: unknown log category \"%s\" (known: logStatusWarning, "
                             "logStatusDiscard, logStatusError, logStatusFatal, logAll)",
                             fn, categories[i] != NULL ? categories[i] : "(null)");
        listed |= CAT_BIT(c);
    }
    inst->categories = on ? listed : inst->categories & ~listed;
    return FTC_OK;
}

/* ---- life cycle ------------------------------------------------------------------ */

static int me_complete(const FtcModelExchange *me) {
    return me->n_states >= 0 && me->n_indicators >= 0 &&
           (me->n_states == 0 || me->state_rows != NULL) && me->get_states != NULL &&
           me->set_states != NULL && me->nominals != NULL && me->derivatives != NULL &&
           me->indicators != NULL && me->event_update != NULL;
}

static int model_complete(const FtcModel *m) {
    return m != NULL && m->identifier != NULL && m->token != NULL && m->n_vars >= 0 &&
           (m->n_vars == 0 || m->vars != NULL) && m->reset != NULL && m->check != NULL &&
           m->initialize != NULL && m->outputs != NULL && m->do_step != NULL &&
           (m->me == NULL || me_complete(m->me));
}

static char *copy_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *copy = malloc(n);
    if (copy != NULL) memcpy(copy, s, n);
    return copy;
}

/* Back to the state right after instantiation (fmi*Reset keeps only the logging setup). */
static void restart(FtcInstance *inst) {
    const FtcModel *m = inst->model;
    for (int i = 0; i < m->n_vars; i++) inst->values[i] = m->vars[i].start;
    /* zeroed first so a snapshot never holds bytes the model left unwritten */
    memset(inst->state, 0, m->state_size);
    m->reset(inst->state);
    inst->mode = FTC_MODE_INSTANTIATED;
    inst->initialized = 0;
    inst->stale = 1;
    inst->time = 0.0;
    inst->start_time = 0.0;
}

static FtcInstance *allocate(const FtcModel *m, const char *name) {
    FtcInstance *inst = calloc(1, sizeof *inst);
    if (inst == NULL) return NULL;
    /* at least one element each: calloc(0) may legally return NULL */
    inst->values = calloc(m->n_vars > 0 ? (size_t)m->n_vars : 1u, sizeof *inst->values);
    inst->state = calloc(m->state_size > 0 ? m->state_size : 1u, 1);
    inst->name = copy_string(name);
    if (m->me != NULL) {
        inst->xbuf = calloc((size_t)(m->me->n_states + m->me->n_indicators) + 1u,
                            sizeof *inst->xbuf);
        inst->tentative_values = calloc((size_t)m->n_vars + 1u, sizeof(double));
        inst->tentative_state = calloc(m->state_size + 1u, 1);
        if (inst->xbuf == NULL || inst->tentative_values == NULL ||
            inst->tentative_state == NULL) {
            ftc_instance_free(inst);
            return NULL;
        }
    }
    if (inst->values == NULL || inst->state == NULL || inst->name == NULL) {
        ftc_instance_free(inst);
        return NULL;
    }
    return inst;
}

FtcInstance *ftc_instance_new(const FtcModel *model, const char *name, int logging_on,
                              const FtcHost *host, FtcVrLayout layout, FtcInterface iface) {
    FtcInstance *inst;
    if (!model_complete(model)) {
        ftc_host_log(host, FTC_ERROR, "FMU model definition is incomplete (a NULL field in "
                     "ftc_model): cannot instantiate");
        return NULL;
    }
    if (iface == FTC_MODEL_EXCHANGE && model->me == NULL) {
        ftc_host_log(host, FTC_ERROR, "%s: has no Model Exchange interface",
                     model->identifier);
        return NULL;
    }
    if (name == NULL) {
        ftc_host_log(host, FTC_ERROR, "%s: instance name is NULL", model->identifier);
        return NULL;
    }
    inst = allocate(model, name);
    if (inst == NULL) {
        ftc_host_log(host, FTC_ERROR, "%s: out of memory for instance \"%s\"",
                     model->identifier, name);
        return NULL;
    }
    inst->model = model;
    if (host != NULL) inst->host = *host;
    inst->host.instance_name = inst->name;
    inst->log.emit = emit_filtered;
    inst->log.env = inst;
    inst->categories = logging_on ? ALL_CATEGORIES : 0u;
    inst->first = layout == FTC_VRS_TIME_FIRST ? 1u : 0u;
    inst->iface = iface;
    restart(inst);
    return inst;
}

static void free_snapshots(FtcInstance *inst);

void ftc_instance_free(FtcInstance *inst) {
    if (inst == NULL) return;
    free_snapshots(inst);
    free(inst->values);
    free(inst->state);
    free(inst->name);
    free(inst->xbuf);
    free(inst->tentative_values);
    free(inst->tentative_state);
    free(inst);
}

double ftc_time(const FtcInstance *inst) {
    return inst != NULL ? inst->time : NAN;
}

/* ---- state machine ----------------------------------------------------------------- */

static FtcStatus require(FtcInstance *inst, const char *fn, unsigned modes) {
    if (modes & MODE_BIT(inst->mode)) return FTC_OK;
    return ftc_error(inst, "%s: illegal call in %s", fn, MODE_NAMES[inst->mode]);
}

FtcStatus ftc_set_start_time(FtcInstance *inst, const char *fn, double start,
                             int stop_defined, double stop) {
    char a[32], b[32];
    if (inst == NULL || require(inst, fn, MODE_BIT(FTC_MODE_INSTANTIATED)) != FTC_OK)
        return FTC_ERROR;
    if (!isfinite(start))
        return ftc_error(inst, "%s: start time %s is not finite", fn, ftc_repr(a, start));
    if (stop_defined && !(stop >= start))
        return ftc_error(inst, "%s: stop time %s is before start time %s", fn,
                         ftc_repr(a, stop), ftc_repr(b, start));
    inst->start_time = start;
    inst->time = start;
    inst->stale = 1;
    return FTC_OK;
}

FtcStatus ftc_enter_init(FtcInstance *inst, const char *fn) {
    if (inst == NULL || require(inst, fn, MODE_BIT(FTC_MODE_INSTANTIATED)) != FTC_OK)
        return FTC_ERROR;
    inst->mode = FTC_MODE_INIT;
    return FTC_OK;
}

/* One Error line naming every broken rule, so a user fixes them all in one go. */
static FtcStatus check_parameters(FtcInstance *inst) {
    FtcProblems p;
    p.count = 0;
    p.len = 0;
    p.text[0] = '\0';
    inst->model->check(inst->values, &p);
    if (p.count == 0) return FTC_OK;
    return ftc_error(inst, "%s: %d invalid parameter(s): %s", inst->model->identifier,
                     p.count, p.text);
}

FtcStatus ftc_exit_init(FtcInstance *inst, const char *fn) {
    FtcStatus st;
    if (inst == NULL || require(inst, fn, MODE_BIT(FTC_MODE_INIT)) != FTC_OK)
        return FTC_ERROR;
    if (check_parameters(inst) != FTC_OK) {
        inst->mode = FTC_MODE_ERROR;
        return FTC_ERROR;
    }
    st = inst->model->initialize(inst->values, inst->state, inst->start_time, &inst->log);
    if (st != FTC_OK && st != FTC_WARNING) {
        inst->mode = FTC_MODE_ERROR;
        return ftc_error(inst, "%s: %s could not be initialised; reset or free the instance",
                         fn, inst->model->identifier);
    }
    /* Model Exchange starts in event mode: the importer's first event iteration at t0 */
    inst->mode = inst->iface == FTC_MODEL_EXCHANGE ? FTC_MODE_EVENT : FTC_MODE_STEP;
    inst->initialized = 1;
    inst->stale = 1;
    return st;
}

static FtcStatus check_step(FtcInstance *inst, const char *fn, double t, double h) {
    char a[32];
    if (!isfinite(t))
        return ftc_error(inst, "%s: communication point %s is not finite", fn, ftc_repr(a, t));
    if (!(h > 0.0) || !isfinite(h))
        return ftc_error(inst, "%s: communication step size %s must be finite and > 0", fn,
                         ftc_repr(a, h));
    return FTC_OK;
}

FtcStatus ftc_do_step(FtcInstance *inst, const char *fn, double t, double h) {
    char a[32], b[32];
    FtcStatus st;
    if (inst == NULL || require(inst, fn, MODE_BIT(FTC_MODE_STEP)) != FTC_OK ||
        check_step(inst, fn, t, h) != FTC_OK)
        return FTC_ERROR;
    if (t != inst->time) {  /* the master's grid time wins over our running sum */
        inst->time = t;
        inst->stale = 1;
    }
    st = inst->model->do_step(inst->values, inst->state, t, h, &inst->log);
    switch (st) {
    case FTC_OK:
    case FTC_WARNING:
        inst->time = t + h;
        inst->stale = 1;
        return st;
    case FTC_DISCARD:
        return FTC_DISCARD;  /* the model left values and state as they were */
    default:
        inst->mode = FTC_MODE_ERROR;
        return ftc_error(inst, "%s: step from t = %s over h = %s failed; reset or free the "
                         "instance", fn, ftc_repr(a, t), ftc_repr(b, h));
    }
}

FtcStatus ftc_terminate(FtcInstance *inst, const char *fn) {
    if (inst == NULL || require(inst, fn, MODE_BIT(FTC_MODE_STEP) | ME_MODES) != FTC_OK)
        return FTC_ERROR;
    inst->mode = FTC_MODE_TERMINATED;
    return FTC_OK;
}

FtcStatus ftc_reset(FtcInstance *inst, const char *fn) {
    (void)fn;  /* legal in every state: it is how an importer recovers from an error */
    if (inst == NULL) return FTC_ERROR;
    restart(inst);
    return FTC_OK;
}

/* ---- values ------------------------------------------------------------------------ */

static const char *type_name_of(FtcType t) {
    return (unsigned)t < sizeof TYPE_NAMES / sizeof TYPE_NAMES[0] ? TYPE_NAMES[t] : "?";
}

static FtcStatus check_settable(FtcInstance *inst, const char *fn, const FtcVar *var,
                                unsigned long vr) {
    switch (var->causality) {
    case FTC_PARAMETER:
        if (inst->mode == FTC_MODE_INSTANTIATED || inst->mode == FTC_MODE_INIT) return FTC_OK;
        return ftc_error(inst, "%s: cannot set parameter \"%s\" (vr %lu) in %s: parameters "
                         "can only be set in instantiated state or initialization mode",
                         fn, var->name, vr, MODE_NAMES[inst->mode]);
    case FTC_INPUT:
        /* FMI 3.0 allows inputs in instantiated state too (FMI 2.0 only from
         * initialization mode on); one rule for both keeps the two binaries alike */
        if (inst->mode != FTC_MODE_TERMINATED && inst->mode != FTC_MODE_ERROR) return FTC_OK;
        return ftc_error(inst, "%s: cannot set input \"%s\" (vr %lu) in %s: inputs can only "
                         "be set in instantiated state, initialization mode or step mode",
                         fn, var->name, vr, MODE_NAMES[inst->mode]);
    default:
        return ftc_error(inst, "%s: cannot set output \"%s\" (vr %lu): outputs are computed "
                         "by the model", fn, var->name, vr);
    }
}

/* Row of a value reference, or -1 for time and references outside the table. */
static long row_of(const FtcInstance *inst, unsigned long vr) {
    if (vr < inst->first || vr - inst->first >= (unsigned long)inst->model->n_vars) return -1;
    return (long)(vr - inst->first);
}

static int is_time(const FtcInstance *inst, unsigned long vr) {
    return inst->first == 1u && vr == 0u;
}

/* The independent variable: readable like any Real, advanced only by the steps. */
static FtcStatus check_time_access(FtcInstance *inst, const char *fn, unsigned types,
                                   const char *type_name, FtcAccess access) {
    if (!(types & FTC_TYPE_BIT(FTC_REAL)))
        return ftc_error(inst, "%s: variable \"time\" (vr 0) has type Real, not %s", fn,
                         type_name);
    if (access == FTC_SET)
        return ftc_error(inst, "%s: cannot set the independent variable \"time\" (vr 0): "
                         "time advances with the steps", fn);
    return FTC_OK;
}

/* ---- Model Exchange variables after the interface table ---------------------------
 * Value references first + n_vars + j: the continuous states no table row holds (state
 * order), then der() of every state, then the event indicators (variables in FMI 3;
 * FMI 2 declares the same locals). ftcosim/fmubuild/me_description.py numbers the
 * model description's variables by the same rule. */

static int n_states_of(const FtcModel *m) { return m->me != NULL ? m->me->n_states : 0; }

static int n_local_states(const FtcModel *m) {
    int n = 0;
    for (int i = 0; i < n_states_of(m); i++) n += m->me->state_rows[i] < 0;
    return n;
}

static unsigned long n_extra(const FtcInstance *inst) {
    const FtcModel *m = inst->model;
    if (m->me == NULL) return 0u;
    return (unsigned long)(n_local_states(m) + m->me->n_states + m->me->n_indicators);
}

/* Index j of an extra variable, or -1. */
static long extra_of(const FtcInstance *inst, unsigned long vr) {
    unsigned long base = inst->first + (unsigned long)inst->model->n_vars;
    if (vr < base || vr - base >= n_extra(inst)) return -1;
    return (long)(vr - base);
}

static FtcStatus check_extra_access(FtcInstance *inst, const char *fn, unsigned long vr,
                                    unsigned types, const char *type_name, FtcAccess access) {
    if (!(types & FTC_TYPE_BIT(FTC_REAL)))
        return ftc_error(inst, "%s: variable with value reference %lu has type Real, not %s",
                         fn, vr, type_name);
    if (access == FTC_SET)
        return ftc_error(inst, "%s: cannot set value reference %lu: a continuous state, "
                         "derivative or event indicator (set states with "
                         "SetContinuousStates)", fn, vr);
    return FTC_OK;
}

FtcStatus ftc_check_access(FtcInstance *inst, const char *fn, unsigned long vr,
                           unsigned types, const char *type_name, FtcAccess access) {
    const FtcVar *var;
    unsigned long n;
    if (inst == NULL) return FTC_ERROR;
    if (is_time(inst, vr)) return check_time_access(inst, fn, types, type_name, access);
    if (extra_of(inst, vr) >= 0)
        return check_extra_access(inst, fn, vr, types, type_name, access);
    n = (unsigned long)inst->model->n_vars + inst->first + n_extra(inst);
    if (row_of(inst, vr) < 0)
        return ftc_error(inst, "%s: unknown value reference %lu (%s has %lu variable(s), "
                         "value references 0 to %lu)", fn, vr, inst->model->identifier, n,
                         n > 0 ? n - 1u : 0u);
    var = &inst->model->vars[vr - inst->first];
    if (!(types & FTC_TYPE_BIT(var->type)))
        return ftc_error(inst, "%s: variable \"%s\" (vr %lu) has type %s, not %s", fn,
                         var->name, vr, type_name_of(var->type), type_name);
    return access == FTC_SET ? check_settable(inst, fn, var, vr) : FTC_OK;
}

static void refresh_outputs(FtcInstance *inst) {
    /* After a failed call the model state may be inconsistent: report the last values. */
    if (!inst->stale || inst->mode == FTC_MODE_ERROR) return;
    inst->model->outputs(inst->values, inst->state, inst->time, inst->initialized,
                         &inst->log);
    inst->stale = 0;
}

static double extra_value(FtcInstance *inst, long j);

double ftc_get_value(FtcInstance *inst, unsigned long vr) {
    long row;
    if (inst == NULL) return NAN;
    if (is_time(inst, vr)) return inst->time;
    if (extra_of(inst, vr) >= 0) return extra_value(inst, extra_of(inst, vr));
    row = row_of(inst, vr);
    if (row < 0) return NAN;
    if (inst->model->vars[row].causality == FTC_OUTPUT) refresh_outputs(inst);
    return inst->values[row];
}

void ftc_set_value(FtcInstance *inst, unsigned long vr, double x) {
    long row = inst != NULL ? row_of(inst, vr) : -1;
    if (row < 0) return;
    inst->values[row] = x;
    inst->stale = 1;
}

long long ftc_to_integer(double x, long long lo, long long hi) {
    double r;
    if (isnan(x)) return 0;
    r = x < 0.0 ? ceil(x - 0.5) : floor(x + 0.5);  /* nearest: stored integers are exact */
    if (r <= (double)lo) return lo;
    if (r >= (double)hi) return hi;
    return (long long)r;
}

/* ---- FMU states -------------------------------------------------------------------- */

/* A snapshot is stored exactly as it is serialized: a fixed header without padding, the
 * n_vars values, then the state_size bytes of model state (native byte order). */
#define SNAP_MAGIC "FTCS"
#define SNAP_VERSION 1u

typedef struct {
    unsigned char magic[4];
    uint32_t version;
    uint64_t token_hash;   /* FNV-1a of identifier '\0' token */
    uint32_t n_vars;
    uint32_t mode;
    uint64_t state_size;
    double time;
    double start_time;
    uint32_t initialized;
    uint32_t stale;
} SnapHeader;

/* C99 has no static_assert: a negative array size stops the build if padding appears. */
typedef char snap_header_has_no_padding[sizeof(SnapHeader) == 56 ? 1 : -1];

/* The serialized form is h, values and the model state; the links are not part of it. */
struct FtcSnapshot {
    FtcSnapshot *prev, *next;  /* the owner's list of live snapshots */
    FtcInstance *owner;
    SnapHeader h;
    double values[];
};

static uint64_t fnv1a(uint64_t hash, const char *s, size_t n) {
    for (size_t i = 0; i < n; i++) {
        hash ^= (unsigned char)s[i];
        hash *= 1099511628211u;
    }
    return hash;
}

static uint64_t model_hash(const FtcModel *m) {
    uint64_t hash = 14695981039346656037u;
    hash = fnv1a(hash, m->identifier, strlen(m->identifier) + 1);  /* with the '\0' */
    return fnv1a(hash, m->token, strlen(m->token));
}

static size_t payload_bytes(const FtcModel *m) {
    return (size_t)m->n_vars * sizeof(double) + m->state_size;
}

static size_t snapshot_bytes(const FtcModel *m) {
    return sizeof(FtcSnapshot) + payload_bytes(m);
}

static size_t serialized_bytes(const FtcModel *m) {
    return sizeof(SnapHeader) + payload_bytes(m);
}

static void link_snapshot(FtcInstance *inst, FtcSnapshot *s) {
    s->owner = inst;
    s->prev = NULL;
    s->next = inst->snapshots;
    if (inst->snapshots != NULL) inst->snapshots->prev = s;
    inst->snapshots = s;
}

static void unlink_snapshot(FtcSnapshot *s) {
    if (s->prev != NULL) s->prev->next = s->next;
    else if (s->owner != NULL) s->owner->snapshots = s->next;
    if (s->next != NULL) s->next->prev = s->prev;
    s->prev = s->next = NULL;
    s->owner = NULL;
}

static void free_snapshots(FtcInstance *inst) {
    while (inst->snapshots != NULL) {
        FtcSnapshot *s = inst->snapshots;
        unlink_snapshot(s);
        memset(s->h.magic, 0, sizeof s->h.magic);
        free(s);
    }
}

static unsigned char *snapshot_state(FtcSnapshot *s) {
    return (unsigned char *)(s->values + s->h.n_vars);
}

static FtcStatus header_layout_ok(FtcInstance *inst, const char *fn, const SnapHeader *h) {
    const FtcModel *m = inst->model;
    if (memcmp(h->magic, SNAP_MAGIC, 4) != 0)
        return ftc_error(inst, "%s: not an FMU state of a %s FMU (bad magic)", fn,
                         m->identifier);
    if (h->version != SNAP_VERSION)
        return ftc_error(inst, "%s: FMU state has format version %lu, %s reads version %u",
                         fn, (unsigned long)h->version, m->identifier, SNAP_VERSION);
    if (h->token_hash != model_hash(m))
        return ftc_error(inst, "%s: FMU state belongs to another model or model version "
                         "(instantiation token differs from %s's)", fn, m->identifier);
    if (h->n_vars != (uint32_t)m->n_vars || h->state_size != (uint64_t)m->state_size)
        return ftc_error(inst, "%s: FMU state holds %lu variables and %llu state bytes, "
                         "%s has %d and %llu", fn, (unsigned long)h->n_vars,
                         (unsigned long long)h->state_size, m->identifier, m->n_vars,
                         (unsigned long long)m->state_size);
    return FTC_OK;
}

static FtcStatus header_ok(FtcInstance *inst, const char *fn, const SnapHeader *h) {
    if (header_layout_ok(inst, fn, h) != FTC_OK) return FTC_ERROR;
    if (h->mode == FTC_MODE_ERROR || h->mode > FTC_MODE_CONTINUOUS || h->initialized > 1 ||
        h->stale > 1 ||
        !isfinite(h->time) || !isfinite(h->start_time))
        return ftc_error(inst, "%s: FMU state is corrupt (bad mode, flag or time)", fn);
    return FTC_OK;
}

static void capture(const FtcInstance *inst, FtcSnapshot *s) {
    const FtcModel *m = inst->model;
    memcpy(s->h.magic, SNAP_MAGIC, 4);
    s->h.version = SNAP_VERSION;
    s->h.token_hash = model_hash(m);
    s->h.n_vars = (uint32_t)m->n_vars;
    s->h.mode = (uint32_t)inst->mode;
    s->h.state_size = (uint64_t)m->state_size;
    s->h.time = inst->time;
    s->h.start_time = inst->start_time;
    s->h.initialized = (uint32_t)inst->initialized;
    s->h.stale = (uint32_t)inst->stale;
    memcpy(s->values, inst->values, (size_t)m->n_vars * sizeof(double));
    memcpy(snapshot_state(s), inst->state, m->state_size);
}

static void restore(FtcInstance *inst, const FtcSnapshot *s) {
    const FtcModel *m = inst->model;
    inst->mode = (FtcMode)s->h.mode;
    inst->time = s->h.time;
    inst->start_time = s->h.start_time;
    inst->initialized = (int)s->h.initialized;
    inst->stale = (int)s->h.stale;
    memcpy(inst->values, s->values, (size_t)m->n_vars * sizeof(double));
    memcpy(inst->state, (const unsigned char *)(s->values + s->h.n_vars), m->state_size);
}

FtcStatus ftc_state_get(FtcInstance *inst, const char *fn, FtcSnapshot **snap) {
    FtcSnapshot *s;
    if (inst == NULL) return FTC_ERROR;
    if (snap == NULL) return ftc_error(inst, "%s: FMU state pointer is NULL", fn);
    if (require(inst, fn, SNAPSHOT_MODES) != FTC_OK) return FTC_ERROR;
    if (*snap != NULL && header_ok(inst, fn, &(*snap)->h) != FTC_OK) return FTC_ERROR;
    s = *snap;
    if (s == NULL) {
        s = calloc(1, snapshot_bytes(inst->model));
        if (s == NULL)
            return ftc_error(inst, "%s: out of memory for an FMU state of %zu bytes", fn,
                             snapshot_bytes(inst->model));
        link_snapshot(inst, s);
    }
    capture(inst, s);
    *snap = s;
    return FTC_OK;
}

FtcStatus ftc_state_set(FtcInstance *inst, const char *fn, const FtcSnapshot *snap) {
    int me_mode;
    if (inst == NULL) return FTC_ERROR;
    if (snap == NULL) return ftc_error(inst, "%s: FMU state is NULL", fn);
    if (require(inst, fn, SNAPSHOT_MODES) != FTC_OK || header_ok(inst, fn, &snap->h) != FTC_OK)
        return FTC_ERROR;
    me_mode = (MODE_BIT(snap->h.mode) & ME_MODES) != 0;
    if ((me_mode && inst->iface != FTC_MODEL_EXCHANGE) ||
        (snap->h.mode == FTC_MODE_STEP && inst->iface != FTC_CO_SIMULATION))
        return ftc_error(inst, "%s: FMU state of a %s instance (%s) cannot be set into a "
                         "%s instance", fn, me_mode ? "Model Exchange" : "Co-Simulation",
                         MODE_NAMES[snap->h.mode],
                         me_mode ? "Co-Simulation" : "Model Exchange");
    restore(inst, snap);
    return FTC_OK;
}

FtcStatus ftc_state_free(FtcInstance *inst, const char *fn, FtcSnapshot **snap) {
    if (inst == NULL) return FTC_ERROR;
    if (snap == NULL) return ftc_error(inst, "%s: FMU state pointer is NULL", fn);
    if (*snap == NULL) return FTC_OK;
    if (header_layout_ok(inst, fn, &(*snap)->h) != FTC_OK) return FTC_ERROR;
    unlink_snapshot(*snap);
    memset((*snap)->h.magic, 0, sizeof (*snap)->h.magic);  /* a stale copy reads as foreign */
    free(*snap);
    *snap = NULL;
    return FTC_OK;
}

FtcStatus ftc_state_size(FtcInstance *inst, const char *fn, const FtcSnapshot *snap,
                         size_t *size) {
    if (inst == NULL) return FTC_ERROR;
    if (snap == NULL || size == NULL) return ftc_error(inst, "%s: NULL argument", fn);
    if (header_ok(inst, fn, &snap->h) != FTC_OK) return FTC_ERROR;
    *size = serialized_bytes(inst->model);
    return FTC_OK;
}

FtcStatus ftc_state_serialize(FtcInstance *inst, const char *fn, const FtcSnapshot *snap,
                              unsigned char *buf, size_t size) {
    size_t need;
    if (inst == NULL) return FTC_ERROR;
    if (snap == NULL || buf == NULL) return ftc_error(inst, "%s: NULL argument", fn);
    if (header_ok(inst, fn, &snap->h) != FTC_OK) return FTC_ERROR;
    need = serialized_bytes(inst->model);
    if (size < need)
        return ftc_error(inst, "%s: buffer of %zu bytes, the FMU state needs %zu", fn, size,
                         need);
    memcpy(buf, &snap->h, sizeof snap->h);
    memcpy(buf + sizeof snap->h, snap->values, payload_bytes(inst->model));
    return FTC_OK;
}

FtcStatus ftc_state_deserialize(FtcInstance *inst, const char *fn, const unsigned char *buf,
                                size_t size, FtcSnapshot **snap) {
    SnapHeader h;
    FtcSnapshot *s;
    size_t need;
    if (inst == NULL) return FTC_ERROR;
    if (buf == NULL || snap == NULL) return ftc_error(inst, "%s: NULL argument", fn);
    if (size < sizeof h)
        return ftc_error(inst, "%s: %zu bytes are too few for an FMU state", fn, size);
    memcpy(&h, buf, sizeof h);  /* buf may be unaligned */
    if (header_ok(inst, fn, &h) != FTC_OK) return FTC_ERROR;
    need = serialized_bytes(inst->model);
    if (size != need)
        return ftc_error(inst, "%s: serialized FMU state has %zu bytes, expected %zu", fn,
                         size, need);
    /* always a new one: unlike Get, *snap need not be initialised by the importer */
    s = calloc(1, snapshot_bytes(inst->model));
    if (s == NULL)
        return ftc_error(inst, "%s: out of memory for an FMU state of %zu bytes", fn,
                         snapshot_bytes(inst->model));
    memcpy(&s->h, &h, sizeof h);
    memcpy(s->values, buf + sizeof h, payload_bytes(inst->model));
    link_snapshot(inst, s);
    *snap = s;
    return FTC_OK;
}

/* ---- Model Exchange ------------------------------------------------------------------ */

static const FtcLog SILENT = {NULL, NULL};

/* Values and model state the ME functions evaluate. After initialisation the instance's
 * own; before (instantiated state, initialization mode) what exit of initialisation
 * would give, computed on a copy (so an importer may ask for derivatives and states
 * there, as FMI allows); NULL while the parameters are invalid or initialisation fails. */
static int me_view(FtcInstance *inst, double **v, unsigned char **state) {
    const FtcModel *m = inst->model;
    FtcProblems p;
    FtcStatus st;
    if (MODE_BIT(inst->mode) & RUNNING_MODES) {
        *v = inst->values;
        *state = inst->state;
        return 1;
    }
    p.count = 0;
    p.len = 0;
    p.text[0] = '\0';
    m->check(inst->values, &p);
    if (p.count != 0) return 0;
    memcpy(inst->tentative_values, inst->values, (size_t)m->n_vars * sizeof(double));
    memcpy(inst->tentative_state, inst->state, m->state_size);
    st = m->initialize(inst->tentative_values, inst->tentative_state, inst->start_time,
                       &SILENT);
    if (st != FTC_OK && st != FTC_WARNING) return 0;
    *v = inst->tentative_values;
    *state = inst->tentative_state;
    return 1;
}

/* Extra variable j (see extra_of) at the current time, inputs and states. */
static double extra_value(FtcInstance *inst, long j) {
    const FtcModelExchange *me = inst->model->me;
    long n_local = n_local_states(inst->model);
    double *v, *x = inst->xbuf;
    unsigned char *state;
    if (inst->mode == FTC_MODE_ERROR || !me_view(inst, &v, &state)) return NAN;
    if (j < n_local) {
        long k = -1;
        me->get_states(state, x);
        for (int i = 0; i < me->n_states; i++)
            if (me->state_rows[i] < 0 && ++k == j) return x[i];
        return NAN;
    }
    j -= n_local;
    if (j < me->n_states) {
        if (me->derivatives(v, state, inst->time, x, &SILENT) > FTC_WARNING) return NAN;
        return x[j];
    }
    me->indicators(v, state, inst->time, x);
    return x[j - me->n_states];
}

FtcInterface ftc_interface(const FtcInstance *inst) {
    return inst != NULL ? inst->iface : FTC_CO_SIMULATION;
}

static FtcStatus require_me(FtcInstance *inst, const char *fn, unsigned modes) {
    if (inst == NULL) return FTC_ERROR;
    if (inst->iface != FTC_MODEL_EXCHANGE)
        return ftc_error(inst, "%s: a Model Exchange function, but %s was instantiated for "
                         "Co-Simulation", fn, inst->model->identifier);
    return require(inst, fn, modes);
}

static FtcStatus check_count(FtcInstance *inst, const char *fn, const void *array, size_t n,
                             int want, const char *what) {
    if (n != (size_t)want)
        return ftc_error(inst, "%s: %zu %s requested, %s has %d", fn, n, what,
                         inst->model->identifier, want);
    if (n > 0 && array == NULL) return ftc_error(inst, "%s: NULL array", fn);
    return FTC_OK;
}

FtcStatus ftc_enter_event_mode(FtcInstance *inst, const char *fn) {
    if (require_me(inst, fn, MODE_BIT(FTC_MODE_CONTINUOUS) | MODE_BIT(FTC_MODE_EVENT)) !=
        FTC_OK)
        return FTC_ERROR;
    inst->mode = FTC_MODE_EVENT;
    return FTC_OK;
}

FtcStatus ftc_update_discrete(FtcInstance *inst, const char *fn, FtcEvent *event) {
    char a[32];
    FtcStatus st;
    if (require_me(inst, fn, MODE_BIT(FTC_MODE_EVENT)) != FTC_OK) return FTC_ERROR;
    if (event == NULL) return ftc_error(inst, "%s: NULL event information", fn);
    event->states_changed = 0;
    event->next_defined = 0;
    event->next_time = 0.0;
    st = inst->model->me->event_update(inst->values, inst->state, inst->time, event,
                                       &inst->log);
    inst->stale = 1;
    if (st > FTC_WARNING) {
        inst->mode = FTC_MODE_ERROR;
        return ftc_error(inst, "%s: event at t = %s failed; reset or free the instance", fn,
                         ftc_repr(a, inst->time));
    }
    return st;
}

FtcStatus ftc_enter_continuous(FtcInstance *inst, const char *fn) {
    if (require_me(inst, fn, MODE_BIT(FTC_MODE_EVENT)) != FTC_OK) return FTC_ERROR;
    inst->mode = FTC_MODE_CONTINUOUS;
    return FTC_OK;
}

FtcStatus ftc_completed_step(FtcInstance *inst, const char *fn) {
    /* no step events: the models have no discrete state that follows the solver's steps */
    return require_me(inst, fn, MODE_BIT(FTC_MODE_CONTINUOUS));
}

FtcStatus ftc_set_time(FtcInstance *inst, const char *fn, double t) {
    char a[32];
    if (require_me(inst, fn, ME_MODES) != FTC_OK) return FTC_ERROR;
    if (!isfinite(t)) return ftc_error(inst, "%s: time %s is not finite", fn, ftc_repr(a, t));
    if (t != inst->time) {
        inst->time = t;
        inst->stale = 1;
    }
    return FTC_OK;
}

FtcStatus ftc_set_states(FtcInstance *inst, const char *fn, const double *x, size_t n) {
    if (require_me(inst, fn, ME_MODES) != FTC_OK ||
        check_count(inst, fn, x, n, inst->model->me->n_states, "continuous state(s)") != FTC_OK)
        return FTC_ERROR;
    if (n > 0) inst->model->me->set_states(inst->state, x);
    inst->stale = 1;
    return FTC_OK;
}

#define ME_GET_MODES (MODE_BIT(FTC_MODE_INIT) | ME_MODES | MODE_BIT(FTC_MODE_TERMINATED))

FtcStatus ftc_get_states(FtcInstance *inst, const char *fn, double *x, size_t n) {
    double *v;
    unsigned char *state;
    if (require_me(inst, fn, ME_GET_MODES) != FTC_OK ||
        check_count(inst, fn, x, n, inst->model->me->n_states, "continuous state(s)") != FTC_OK)
        return FTC_ERROR;
    if (n == 0) return FTC_OK;
    if (!me_view(inst, &v, &state))
        return ftc_error(inst, "%s: no initial state while the parameters are invalid", fn);
    inst->model->me->get_states(state, x);
    return FTC_OK;
}

FtcStatus ftc_get_derivatives(FtcInstance *inst, const char *fn, double *dx, size_t n) {
    double *v;
    unsigned char *state;
    if (require_me(inst, fn, ME_GET_MODES) != FTC_OK ||
        check_count(inst, fn, dx, n, inst->model->me->n_states, "derivative(s)") != FTC_OK)
        return FTC_ERROR;
    if (n == 0) return FTC_OK;
    if (!me_view(inst, &v, &state))
        return ftc_error(inst, "%s: no initial state while the parameters are invalid", fn);
    return inst->model->me->derivatives(v, state, inst->time, dx, &inst->log);
}

FtcStatus ftc_get_indicators(FtcInstance *inst, const char *fn, double *z, size_t n) {
    double *v;
    unsigned char *state;
    if (require_me(inst, fn, ME_GET_MODES) != FTC_OK ||
        check_count(inst, fn, z, n, inst->model->me->n_indicators, "event indicator(s)") !=
        FTC_OK)
        return FTC_ERROR;
    if (n == 0) return FTC_OK;
    if (!me_view(inst, &v, &state))
        return ftc_error(inst, "%s: no initial state while the parameters are invalid", fn);
    inst->model->me->indicators(v, state, inst->time, z);
    return FTC_OK;
}

FtcStatus ftc_get_nominals(FtcInstance *inst, const char *fn, double *x, size_t n) {
    if (require_me(inst, fn, MODE_BIT(FTC_MODE_INSTANTIATED) | ME_GET_MODES) != FTC_OK ||
        check_count(inst, fn, x, n, inst->model->me->n_states, "nominal(s)") != FTC_OK)
        return FTC_ERROR;
    if (n > 0) inst->model->me->nominals(inst->state, x);
    return FTC_OK;
}

size_t ftc_n_states(const FtcInstance *inst) {
    return inst != NULL && inst->model->me != NULL ? (size_t)inst->model->me->n_states : 0u;
}

size_t ftc_n_indicators(const FtcInstance *inst) {
    return inst != NULL && inst->model->me != NULL ? (size_t)inst->model->me->n_indicators
                                                   : 0u;
}
