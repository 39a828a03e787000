/* A scripted FMI 2.0 / FMI 3.0 Co-Simulation host for the native FMUs, as a C or C++
 * tool has one: dlopen the FMU's binary, then run the calls a small script asks for.
 * No Python is involved; the native binaries need nothing but the C library.
 *
 * build: gcc -std=c99 -DFMI_VERSION=2 (or 3) -I<fmpy/c-code> native_host.c -o host -ldl
 * Windows (LoadLibrary instead of dlopen, binaries/win64 or x86_64-windows, .dll):
 *        x86_64-w64-mingw32-gcc -std=c99 -DFMI_VERSION=2 (or 3) -I<fmpy/c-code> \
 *            native_host.c -o host.exe      (UNZIPDIR then is a Windows path, e.g. Z:\tmp\x)
 * aarch64 Linux (binaries/aarch64-linux, FMI 2 and 3): aarch64-linux-gnu-gcc, same line;
 *        run it with qemu-aarch64 -L /usr/aarch64-linux-gnu where there is no such CPU.
 * usage: native_host UNZIPDIR MODEL_IDENTIFIER TOKEN [SCRIPT]   (no SCRIPT or "-": stdin)
 *
 * The script has one command per line; words are separated by blanks and '#' starts a
 * comment. VR is a value reference of the FMI version compiled in (FMI 3: time is 0).
 *
 *   instantiate [NAME [LOGGING]]   new instance in the selected slot (LOGGING 0|1)
 *   select SLOT                    later commands address instance SLOT (0 .. 7)
 *   token TEXT                     GUID / instantiation token of later instantiations
 *   log 0|1                        SetDebugLogging(on/off, no categories)
 *   setup T0 [TSTOP]               FMI 2 SetupExperiment; FMI 3 keeps T0 for enter-init
 *   enter-init | exit-init         Enter/ExitInitializationMode
 *   init T0                        setup T0, enter-init, exit-init
 *   set VR X [VR X ...]            Real (FMI 3 Float64)
 *   seti VR N [...]                Integer (FMI 3 Int32)
 *   sete VR N [...]                Enumeration: FMI 2 Integer, FMI 3 Int64
 *   setb VR 0|1 [...]              Boolean
 *   get VR... | geti | gete | getb print the values on one line (Reals with %.17g)
 *   step K H                       DoStep at t = K*H over H (from the integer K)
 *   steps K0 N H                   step K0 H, step K0+1 H, ..., step K0+N-1 H
 *   lasttime                       print the last successful time
 *   save [S] | restore [S] | freestate [S]     Get / Set / FreeFMUstate of state slot S
 *   serialize [S]                  state S into byte buffer S (size, then serialize)
 *   deserialize [S]                byte buffer S into a new state S (replacing state S)
 *   poke S OFFSET BYTE             overwrite one byte of buffer S (corrupt blobs)
 *   reset | terminate | free       Reset, Terminate, FreeInstance (frees its states first)
 *   free-only                      FreeInstance with its states still held: the FMU must
 *                                  free them (FMI: FreeInstance frees all it allocated)
 *   expect-status OK|Warning|Discard|Error     status the next command must end with
 *   echo TEXT                      print TEXT
 *   keep-loaded                    no dlclose at exit (valgrind then names FMU frames)
 *
 * A command's status is the worst status of its FMI calls; it stops at the first call
 * that returns Discard or worse. Every command must end with OK unless the line before
 * was expect-status; any other status ends the host with exit code 1 and a message on
 * stderr. At the end of the script every state and instance left is freed. Exit codes:
 * 0 success, 1 unexpected status, 2 usage or script error, 3 the binary cannot be used.
 */
#define _POSIX_C_SOURCE 200809L

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN
#include <fcntl.h>
#include <io.h>
#include <windows.h>
#else
#include <dlfcn.h>
#endif
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if !defined(FMI_VERSION)
#error "compile with -DFMI_VERSION=2 or -DFMI_VERSION=3"
#elif FMI_VERSION == 2
#include "fmi2Functions.h"
typedef fmi2Component Instance;
typedef fmi2FMUstate FmuState;
typedef fmi2ValueReference Vr;
typedef fmi2Integer IntValue;
typedef fmi2Integer EnumValue;
typedef fmi2Boolean BoolValue;
#ifdef _WIN32
#define PLATFORM "win64"
#elif defined(__aarch64__)
#define PLATFORM "aarch64-linux" /* FMI 2.0.4: the FMI 3 tuple for non-x86 platforms */
#else
#define PLATFORM "linux64"
#endif
#define FN(name) "fmi2" #name
#define STATE_FN(name) "fmi2" #name "FMUstate"  /* FMI 2 spells it FMUstate */
#define SIZE_FN "fmi2SerializedFMUstateSize"
#define DESERIALIZE_FN "fmi2DeSerializeFMUstate"
#elif FMI_VERSION == 3
#include "fmi3Functions.h"
typedef fmi3Instance Instance;
typedef fmi3FMUState FmuState;
typedef fmi3ValueReference Vr;
typedef fmi3Int32 IntValue;
typedef fmi3Int64 EnumValue;
typedef fmi3Boolean BoolValue;
#ifdef _WIN32
#define PLATFORM "x86_64-windows"
#elif defined(__aarch64__)
#define PLATFORM "aarch64-linux"
#else
#define PLATFORM "x86_64-linux"
#endif
#define FN(name) "fmi3" #name
#define STATE_FN(name) "fmi3" #name "FMUState"
#define SIZE_FN "fmi3SerializedFMUStateSize"
#define DESERIALIZE_FN "fmi3DeserializeFMUState"
#else
#error "FMI_VERSION must be 2 or 3"
#endif

/* Loading the binary: dlopen on POSIX, LoadLibrary on Windows (the same calls otherwise). */
#ifdef _WIN32
#define SUFFIX ".dll"
typedef HMODULE Library;
typedef FARPROC Symbol;
#define lib_open(path) LoadLibraryA(path)
#define lib_symbol(lib, name) GetProcAddress(lib, name)
#define lib_close(lib) (FreeLibrary(lib) ? 0 : -1)
#define LIB_OPEN_FN "LoadLibrary"
#define LIB_CLOSE_FN "FreeLibrary"
static const char *lib_error(void) {
    static char text[64];
    snprintf(text, sizeof text, "Windows error %lu", (unsigned long)GetLastError());
    return text;
}
#else
#define SUFFIX ".so"
typedef void *Library;
typedef void *Symbol;
#define lib_open(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define lib_symbol(lib, name) dlsym(lib, name)
#define lib_close(lib) dlclose(lib)
#define LIB_OPEN_FN "dlopen"
#define LIB_CLOSE_FN "dlclose"
#define lib_error() dlerror()
#endif

/* Both versions number their statuses alike: OK, Warning, Discard, Error, Fatal(, Pending). */
enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3, ST_FATAL = 4 };
static const char *const STATUS_NAMES[] = {"OK", "Warning", "Discard", "Error", "Fatal",
                                           "Pending"};

#define MAX_INSTANCES 8
#define MAX_STATES 8
#define MAX_WORDS 1024
#define MAX_LINE 65536

static const char *status_name(int st) {
    return st >= 0 && st < (int)(sizeof STATUS_NAMES / sizeof STATUS_NAMES[0])
               ? STATUS_NAMES[st] : "(unknown status)";
}

/* ---- the FMI functions, resolved with dlsym (GetProcAddress) --------------------- */

static struct {
#if FMI_VERSION == 2
    fmi2GetVersionTYPE *GetVersion;
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2DoStepTYPE *DoStep;
    fmi2GetRealStatusTYPE *GetRealStatus;
#else
    fmi3GetVersionTYPE *GetVersion;
    fmi3InstantiateCoSimulationTYPE *InstantiateCoSimulation;
    fmi3FreeInstanceTYPE *FreeInstance;
    fmi3SetDebugLoggingTYPE *SetDebugLogging;
    fmi3EnterInitializationModeTYPE *EnterInitializationMode;
    fmi3ExitInitializationModeTYPE *ExitInitializationMode;
    fmi3TerminateTYPE *Terminate;
    fmi3ResetTYPE *Reset;
    fmi3GetFloat64TYPE *GetFloat64;
    fmi3GetInt32TYPE *GetInt32;
    fmi3GetInt64TYPE *GetInt64;
    fmi3GetBooleanTYPE *GetBoolean;
    fmi3SetFloat64TYPE *SetFloat64;
    fmi3SetInt32TYPE *SetInt32;
    fmi3SetInt64TYPE *SetInt64;
    fmi3SetBooleanTYPE *SetBoolean;
    fmi3GetFMUStateTYPE *GetFMUState;
    fmi3SetFMUStateTYPE *SetFMUState;
    fmi3FreeFMUStateTYPE *FreeFMUState;
    fmi3SerializedFMUStateSizeTYPE *SerializedFMUStateSize;
    fmi3SerializeFMUStateTYPE *SerializeFMUState;
    fmi3DeserializeFMUStateTYPE *DeserializeFMUState;
    fmi3DoStepTYPE *DoStep;
#endif
} api;

/* POSIX way of turning dlsym's void * into a function pointer without a cast that ISO C
 * forbids: write the object pointer's bytes into the function pointer. (On Windows the
 * Symbol is GetProcAddress's FARPROC, copied the same way: no cast between function
 * types that -Wcast-function-type would flag.) */
#define LOAD(field)                                                                  \
    do {                                                                             \
        Symbol sym_ = lib_symbol(lib, FN(field));                                    \
        if (sym_ == NULL) {                                                          \
            fprintf(stderr, "native_host: missing symbol %s\n", FN(field));          \
            return 0;                                                                \
        }                                                                            \
        memcpy(&api.field, &sym_, sizeof sym_);                                      \
    } while (0)

static int load_api(Library lib) {
    LOAD(GetVersion);
    LOAD(FreeInstance);
    LOAD(SetDebugLogging);
    LOAD(EnterInitializationMode);
    LOAD(ExitInitializationMode);
    LOAD(Terminate);
    LOAD(Reset);
    LOAD(GetBoolean);
    LOAD(SetBoolean);
    LOAD(DoStep);
#if FMI_VERSION == 2
    LOAD(Instantiate);
    LOAD(SetupExperiment);
    LOAD(GetReal);
    LOAD(GetInteger);
    LOAD(SetReal);
    LOAD(SetInteger);
    LOAD(GetFMUstate);
    LOAD(SetFMUstate);
    LOAD(FreeFMUstate);
    LOAD(SerializedFMUstateSize);
    LOAD(SerializeFMUstate);
    LOAD(DeSerializeFMUstate);
    LOAD(GetRealStatus);
#else
    LOAD(InstantiateCoSimulation);
    LOAD(GetFloat64);
    LOAD(GetInt32);
    LOAD(GetInt64);
    LOAD(SetFloat64);
    LOAD(SetInt32);
    LOAD(SetInt64);
    LOAD(GetFMUState);
    LOAD(SetFMUState);
    LOAD(FreeFMUState);
    LOAD(SerializedFMUStateSize);
    LOAD(SerializeFMUState);
    LOAD(DeserializeFMUState);
#endif
    return 1;
}

/* ---- host state -------------------------------------------------------------------- */

typedef struct {
    Instance c;          /* NULL: no instance in this slot */
    char name[64];       /* also what the FMI 3 logger prints (it gets no instance name) */
    double start, stop;  /* from setup, for FMI 3 EnterInitializationMode */
    int stop_defined;
    double last_time;    /* FMI 3: lastSuccessfulTime of the last DoStep */
} Slot;

typedef struct {
    FmuState s;          /* NULL: empty */
    int owner;           /* slot of the instance that made it (frees it) */
    unsigned char *buf;  /* serialized copy */
    size_t size;
} StateSlot;

static Slot slots[MAX_INSTANCES];
static StateSlot states[MAX_STATES];
static int current;                 /* selected instance slot */
static const char *token;           /* GUID / instantiation token */
static char token_buf[512];
static char resource_uri[4200];
static int line_no;
static int keep_loaded;             /* skip dlclose (FreeLibrary) at exit */

/* The status of the command being run (worst over its calls) and the call behind it. */
static int cmd_status;
static const char *cmd_fn;

static void die(int code, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "native_host: line %d: ", line_no);
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    exit(code);
}

/* Records one FMI call's status; returns 1 while the command may go on. */
static int record(const char *fn, int st) {
    if (st < ST_OK || st > 5) die(1, "%s returned %d, which is no FMI status", fn, st);
    if (st > cmd_status || cmd_fn == NULL) {
        if (st > cmd_status) cmd_status = st;
        cmd_fn = fn;
    }
    return st < ST_DISCARD;
}

/* ---- loggers --------------------------------------------------------------------------- */

#if FMI_VERSION == 2
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%s|%s|%s] ", instance != NULL ? instance : "(null)",
            status_name((int)status), category != NULL ? category : "(null)");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}
#else
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    const Slot *slot = env;
    fprintf(stderr, "[%s|%s|%s] %s\n", slot != NULL ? slot->name : "(null)",
            status_name((int)status), category != NULL ? category : "(null)",
            message != NULL ? message : "(null)");
}
#endif

/* ---- parsing --------------------------------------------------------------------------- */

static double parse_real(const char *w) {
    char *end;
    double x;
    errno = 0;
    x = strtod(w, &end);  /* also "nan", "inf", "-inf"; ERANGE only for subnormal/huge */
    if (end == w || *end != '\0') die(2, "\"%s\" is not a number", w);
    return x;
}

static long long parse_int(const char *w) {
    char *end;
    long long n;
    errno = 0;
    n = strtoll(w, &end, 10);
    if (end == w || *end != '\0' || errno == ERANGE) die(2, "\"%s\" is not an integer", w);
    return n;
}

static Vr parse_vr(const char *w) {
    long long n = parse_int(w);
    if (n < 0 || n > 0xFFFFFFFFLL) die(2, "value reference %s out of range", w);
    return (Vr)n;
}

static int parse_slot(int argc, char **argv, int i, int n) {
    long long k = i < argc ? parse_int(argv[i]) : 0;
    if (k < 0 || k >= n) die(2, "slot %lld out of range 0 .. %d", k, n - 1);
    return (int)k;
}

static Slot *instance(void) {
    if (slots[current].c == NULL) die(2, "no instance in slot %d", current);
    return &slots[current];
}

/* ---- commands --------------------------------------------------------------------------- */

static void cmd_instantiate(int argc, char **argv) {
    Slot *slot = &slots[current];
    int logging = argc > 2 ? (int)parse_int(argv[2]) : 0;
    if (slot->c != NULL) die(2, "slot %d already holds an instance", current);
    memset(slot, 0, sizeof *slot);
    if (argc > 1) snprintf(slot->name, sizeof slot->name, "%s", argv[1]);
    else snprintf(slot->name, sizeof slot->name, "host%d", current);
#if FMI_VERSION == 2
    {
        /* the standard's example callbacks: the importer's logger, calloc and free */
        fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
        cb.componentEnvironment = slot;
        slot->c = api.Instantiate(slot->name, fmi2CoSimulation, token, resource_uri, &cb,
                                  fmi2False, logging ? fmi2True : fmi2False);
        record("fmi2Instantiate", slot->c != NULL ? ST_OK : ST_ERROR);
    }
#else
    slot->c = api.InstantiateCoSimulation(slot->name, token, resource_uri, fmi3False,
                                          logging ? fmi3True : fmi3False, fmi3False,
                                          fmi3False, NULL, 0, slot, logger, NULL);
    record("fmi3InstantiateCoSimulation", slot->c != NULL ? ST_OK : ST_ERROR);
#endif
}

static void setup(Slot *slot, int argc, char **argv) {
    slot->start = argc > 1 ? parse_real(argv[1]) : 0.0;
    slot->stop_defined = argc > 2;
    slot->stop = argc > 2 ? parse_real(argv[2]) : 0.0;
#if FMI_VERSION == 2
    record("fmi2SetupExperiment",
           api.SetupExperiment(slot->c, fmi2False, 0.0, slot->start,
                               slot->stop_defined ? fmi2True : fmi2False, slot->stop));
#endif
}

static int enter_init(Slot *slot) {
#if FMI_VERSION == 2
    return record("fmi2EnterInitializationMode", api.EnterInitializationMode(slot->c));
#else
    return record("fmi3EnterInitializationMode",
                  api.EnterInitializationMode(slot->c, fmi3False, 0.0, slot->start,
                                              slot->stop_defined ? fmi3True : fmi3False,
                                              slot->stop));
#endif
}

static int exit_init(Slot *slot) {
    return record(FN(ExitInitializationMode), api.ExitInitializationMode(slot->c));
}

static int do_step(Slot *slot, long long k, double h) {
    double t = (double)k * h;  /* grid time from the step index, never a running sum */
#if FMI_VERSION == 2
    return record("fmi2DoStep", api.DoStep(slot->c, t, h, fmi2False));
#else
    fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
    double last = -1.0;
    int st = api.DoStep(slot->c, t, h, fmi3False, &event, &terminate, &early, &last);
    int go = record("fmi3DoStep", st);
    if (st <= ST_DISCARD && (event || terminate || early))
        die(1, "fmi3DoStep at t = %.17g: eventHandlingNeeded %d, terminateSimulation %d, "
            "earlyReturn %d (expected all false)", t, (int)event, (int)terminate, (int)early);
    slot->last_time = last;
    return go;
#endif
}

/* Pairs "VR X" into vrs[] and the converted values[]; returns the number of pairs. */
static size_t parse_pairs(int argc, char **argv, Vr *vrs, double *values) {
    size_t n = 0;
    if (argc < 3 || argc % 2 == 0) die(2, "%s needs VR VALUE pairs", argv[0]);
    for (int i = 1; i + 1 < argc; i += 2, n++) {
        vrs[n] = parse_vr(argv[i]);
        values[n] = parse_real(argv[i + 1]);
    }
    return n;
}

static void cmd_set(int argc, char **argv, char kind) {
    static Vr vrs[MAX_WORDS];
    static double x[MAX_WORDS];
    static IntValue iv[MAX_WORDS];
    static EnumValue ev[MAX_WORDS];
    static BoolValue bv[MAX_WORDS];
    Slot *slot = instance();
    size_t n;
    if (kind == 'r') {
        n = parse_pairs(argc, argv, vrs, x);
    } else {
        /* integers and booleans: parse as integers, exactly */
        if (argc < 3 || argc % 2 == 0) die(2, "%s needs VR VALUE pairs", argv[0]);
        n = 0;
        for (int i = 1; i + 1 < argc; i += 2, n++) {
            long long v = parse_int(argv[i + 1]);
            vrs[n] = parse_vr(argv[i]);
            iv[n] = (IntValue)v;
            ev[n] = (EnumValue)v;
            if (kind == 'b' && v != 0 && v != 1) die(2, "a Boolean is 0 or 1, not %lld", v);
            bv[n] = v ? 1 : 0;
        }
    }
#if FMI_VERSION == 2
    switch (kind) {
    case 'r': record("fmi2SetReal", api.SetReal(slot->c, vrs, n, x)); break;
    case 'i': /* fall through: FMI 2 sets enumerations through the Integer functions */
    case 'e': record("fmi2SetInteger", api.SetInteger(slot->c, vrs, n, iv)); break;
    default: record("fmi2SetBoolean", api.SetBoolean(slot->c, vrs, n, bv)); break;
    }
    (void)ev;
#else
    switch (kind) {
    case 'r': record("fmi3SetFloat64", api.SetFloat64(slot->c, vrs, n, x, n)); break;
    case 'i': record("fmi3SetInt32", api.SetInt32(slot->c, vrs, n, iv, n)); break;
    case 'e': record("fmi3SetInt64", api.SetInt64(slot->c, vrs, n, ev, n)); break;
    default: record("fmi3SetBoolean", api.SetBoolean(slot->c, vrs, n, bv, n)); break;
    }
#endif
}

static void cmd_get(int argc, char **argv, char kind) {
    static Vr vrs[MAX_WORDS];
    static double x[MAX_WORDS];
    static IntValue iv[MAX_WORDS];
    static EnumValue ev[MAX_WORDS];
    static BoolValue bv[MAX_WORDS];
    Slot *slot = instance();
    size_t n = (size_t)(argc - 1);
    int st;
    if (n == 0) die(2, "%s needs value references", argv[0]);
    for (size_t i = 0; i < n; i++) {
        vrs[i] = parse_vr(argv[i + 1]);
        /* poison: a getter that reports OK must have written every value */
        x[i] = -12345.678;
        iv[i] = -12345;
        ev[i] = -12345;
        bv[i] = 77;
    }
#if FMI_VERSION == 2
    switch (kind) {
    case 'r': st = api.GetReal(slot->c, vrs, n, x); record("fmi2GetReal", st); break;
    case 'i':
    case 'e': st = api.GetInteger(slot->c, vrs, n, iv); record("fmi2GetInteger", st); break;
    default: st = api.GetBoolean(slot->c, vrs, n, bv); record("fmi2GetBoolean", st); break;
    }
    for (size_t i = 0; i < n; i++) ev[i] = iv[i];
#else
    switch (kind) {
    case 'r': st = api.GetFloat64(slot->c, vrs, n, x, n); record("fmi3GetFloat64", st); break;
    case 'i': st = api.GetInt32(slot->c, vrs, n, iv, n); record("fmi3GetInt32", st); break;
    case 'e': st = api.GetInt64(slot->c, vrs, n, ev, n); record("fmi3GetInt64", st); break;
    default: st = api.GetBoolean(slot->c, vrs, n, bv, n); record("fmi3GetBoolean", st); break;
    }
#endif
    if (st > ST_WARNING) return;  /* the values are undefined */
    for (size_t i = 0; i < n; i++) {
        if (i > 0) putchar(' ');
        switch (kind) {
        case 'r': printf("%.17g", x[i]); break;
        case 'i': printf("%ld", (long)iv[i]); break;
        case 'e': printf("%lld", (long long)ev[i]); break;
        default:
            if (bv[i] != 0 && bv[i] != 1)
                die(1, "%s wrote %d into a Boolean (expected 0 or 1)", FN(GetBoolean),
                    (int)bv[i]);
            printf("%d", (int)bv[i]);
            break;
        }
    }
    putchar('\n');
}

static void cmd_lasttime(void) {
    Slot *slot = instance();
#if FMI_VERSION == 2
    double t = -1.0;
    if (record("fmi2GetRealStatus", api.GetRealStatus(slot->c, fmi2LastSuccessfulTime, &t)))
        printf("%.17g\n", t);
#else
    printf("%.17g\n", slot->last_time);
#endif
}

static int free_state(int k) {
    StateSlot *ss = &states[k];
    Slot *owner = &slots[ss->owner];
    int st;
    if (ss->s == NULL) return 1;
    if (owner->c == NULL) die(2, "state %d outlived its instance", k);
#if FMI_VERSION == 2
    st = api.FreeFMUstate(owner->c, &ss->s);
#else
    st = api.FreeFMUState(owner->c, &ss->s);
#endif
    if (st == ST_OK && ss->s != NULL)
        die(1, "%s returned OK but left the state pointer set", STATE_FN(Free));
    return record(STATE_FN(Free), st);
}

static void cmd_save(int k) {
    Slot *slot = instance();
    FmuState s = states[k].s;
    int st;
    /* an existing state of this instance is overwritten in place (the FMI rule) */
    if (s != NULL && states[k].owner != current) {
        if (!free_state(k)) return;
        s = NULL;
    }
#if FMI_VERSION == 2
    st = api.GetFMUstate(slot->c, &s);
#else
    st = api.GetFMUState(slot->c, &s);
#endif
    if (record(STATE_FN(Get), st)) {
        if (s == NULL) die(1, "%s returned OK and a NULL state", STATE_FN(Get));
        states[k].s = s;
        states[k].owner = current;
    }
}

static void cmd_restore(int k) {
    Slot *slot = instance();
    if (states[k].s == NULL) die(2, "state slot %d is empty", k);
#if FMI_VERSION == 2
    record(STATE_FN(Set), api.SetFMUstate(slot->c, states[k].s));
#else
    record(STATE_FN(Set), api.SetFMUState(slot->c, states[k].s));
#endif
}

static void cmd_serialize(int k) {
    Slot *slot = instance();
    StateSlot *ss = &states[k];
    size_t size = 0;
    int st;
    if (ss->s == NULL) die(2, "state slot %d is empty", k);
#if FMI_VERSION == 2
    st = api.SerializedFMUstateSize(slot->c, ss->s, &size);
#else
    st = api.SerializedFMUStateSize(slot->c, ss->s, &size);
#endif
    if (!record(SIZE_FN, st)) return;
    if (size == 0) die(1, "%s returned a size of 0", SIZE_FN);
    free(ss->buf);
    ss->buf = malloc(size);
    ss->size = size;
    if (ss->buf == NULL) die(3, "out of memory for %zu bytes", size);
#if FMI_VERSION == 2
    st = api.SerializeFMUstate(slot->c, ss->s, (fmi2Byte *)ss->buf, size);
#else
    st = api.SerializeFMUState(slot->c, ss->s, ss->buf, size);
#endif
    record(STATE_FN(Serialize), st);
}

static void cmd_deserialize(int k) {
    Slot *slot = instance();
    StateSlot *ss = &states[k];
    FmuState s = NULL;
    int st;
    if (ss->buf == NULL) die(2, "buffer %d is empty", k);
#if FMI_VERSION == 2
    st = api.DeSerializeFMUstate(slot->c, (const fmi2Byte *)ss->buf, ss->size, &s);
#else
    st = api.DeserializeFMUState(slot->c, ss->buf, ss->size, &s);
#endif
    if (!record(DESERIALIZE_FN, st)) return;
    if (s == NULL) die(1, "%s returned OK and a NULL state", DESERIALIZE_FN);
    if (!free_state(k)) return;
    ss->s = s;
    ss->owner = current;
}

static void cmd_poke(int argc, char **argv) {
    int k = parse_slot(argc, argv, 1, MAX_STATES);
    long long off = argc > 2 ? parse_int(argv[2]) : -1;
    long long byte = argc > 3 ? parse_int(argv[3]) : -1;
    if (states[k].buf == NULL) die(2, "buffer %d is empty", k);
    if (off < 0 || (size_t)off >= states[k].size || byte < 0 || byte > 255)
        die(2, "poke needs SLOT OFFSET (< %zu) BYTE (0 .. 255)", states[k].size);
    states[k].buf[off] = (unsigned char)byte;
}

/* FreeInstance, after freeing the states this instance made. */
static void free_instance(int i) {
    for (int k = 0; k < MAX_STATES; k++)
        if (states[k].s != NULL && states[k].owner == i) free_state(k);
    api.FreeInstance(slots[i].c);
    record(FN(FreeInstance), ST_OK);
    slots[i].c = NULL;
}

static void run_command(int argc, char **argv) {
    const char *cmd = argv[0];
    Slot *slot;
    if (strcmp(cmd, "instantiate") == 0) {
        cmd_instantiate(argc, argv);
    } else if (strcmp(cmd, "select") == 0) {
        current = parse_slot(argc, argv, 1, MAX_INSTANCES);
    } else if (strcmp(cmd, "token") == 0) {
        if (argc != 2) die(2, "token needs one word");
        snprintf(token_buf, sizeof token_buf, "%s", argv[1]);
        token = token_buf;
    } else if (strcmp(cmd, "log") == 0) {
        int on = argc > 1 && parse_int(argv[1]) != 0;
        record(FN(SetDebugLogging), api.SetDebugLogging(instance()->c, on, 0, NULL));
    } else if (strcmp(cmd, "setup") == 0) {
        setup(instance(), argc, argv);
    } else if (strcmp(cmd, "enter-init") == 0) {
        enter_init(instance());
    } else if (strcmp(cmd, "exit-init") == 0) {
        exit_init(instance());
    } else if (strcmp(cmd, "init") == 0) {
        slot = instance();
        setup(slot, argc, argv);
        if (cmd_status < ST_DISCARD && enter_init(slot)) exit_init(slot);
    } else if (strcmp(cmd, "set") == 0) {
        cmd_set(argc, argv, 'r');
    } else if (strcmp(cmd, "seti") == 0) {
        cmd_set(argc, argv, 'i');
    } else if (strcmp(cmd, "sete") == 0) {
        cmd_set(argc, argv, 'e');
    } else if (strcmp(cmd, "setb") == 0) {
        cmd_set(argc, argv, 'b');
    } else if (strcmp(cmd, "get") == 0) {
        cmd_get(argc, argv, 'r');
    } else if (strcmp(cmd, "geti") == 0) {
        cmd_get(argc, argv, 'i');
    } else if (strcmp(cmd, "gete") == 0) {
        cmd_get(argc, argv, 'e');
    } else if (strcmp(cmd, "getb") == 0) {
        cmd_get(argc, argv, 'b');
    } else if (strcmp(cmd, "step") == 0) {
        if (argc != 3) die(2, "step needs K H");
        do_step(instance(), parse_int(argv[1]), parse_real(argv[2]));
    } else if (strcmp(cmd, "steps") == 0) {
        long long k0, n;
        double h;
        if (argc != 4) die(2, "steps needs K0 N H");
        k0 = parse_int(argv[1]);
        n = parse_int(argv[2]);
        h = parse_real(argv[3]);
        slot = instance();
        for (long long k = k0; k < k0 + n; k++)
            if (!do_step(slot, k, h)) break;
    } else if (strcmp(cmd, "lasttime") == 0) {
        cmd_lasttime();
    } else if (strcmp(cmd, "save") == 0) {
        cmd_save(parse_slot(argc, argv, 1, MAX_STATES));
    } else if (strcmp(cmd, "restore") == 0) {
        cmd_restore(parse_slot(argc, argv, 1, MAX_STATES));
    } else if (strcmp(cmd, "freestate") == 0) {
        free_state(parse_slot(argc, argv, 1, MAX_STATES));
    } else if (strcmp(cmd, "serialize") == 0) {
        cmd_serialize(parse_slot(argc, argv, 1, MAX_STATES));
    } else if (strcmp(cmd, "deserialize") == 0) {
        cmd_deserialize(parse_slot(argc, argv, 1, MAX_STATES));
    } else if (strcmp(cmd, "poke") == 0) {
        cmd_poke(argc, argv);
    } else if (strcmp(cmd, "reset") == 0) {
        record(FN(Reset), api.Reset(instance()->c));
    } else if (strcmp(cmd, "terminate") == 0) {
        record(FN(Terminate), api.Terminate(instance()->c));
    } else if (strcmp(cmd, "free") == 0) {
        instance();
        free_instance(current);
    } else if (strcmp(cmd, "free-only") == 0) {
        instance();
        for (int k = 0; k < MAX_STATES; k++)
            if (states[k].s != NULL && states[k].owner == current) states[k].s = NULL;
        api.FreeInstance(slots[current].c);
        record(FN(FreeInstance), ST_OK);
        slots[current].c = NULL;
    } else if (strcmp(cmd, "keep-loaded") == 0) {
        keep_loaded = 1;
    } else if (strcmp(cmd, "echo") == 0) {
        for (int i = 1; i < argc; i++) printf(i > 1 ? " %s" : "%s", argv[i]);
        putchar('\n');
    } else {
        die(2, "unknown command \"%s\"", cmd);
    }
}

static int parse_status(const char *w) {
    for (int i = ST_OK; i <= ST_FATAL; i++)
        if (strcmp(w, STATUS_NAMES[i]) == 0) return i;
    die(2, "unknown status \"%s\" (OK, Warning, Discard, Error, Fatal)", w);
    return -1;
}

static int split(char *line, char **argv) {
    int argc = 0;
    char *hash = strchr(line, '#');
    if (hash != NULL) *hash = '\0';
    for (char *w = strtok(line, " \t\r\n"); w != NULL; w = strtok(NULL, " \t\r\n")) {
        if (argc == MAX_WORDS) die(2, "more than %d words on a line", MAX_WORDS);
        argv[argc++] = w;
    }
    return argc;
}

static void run_script(FILE *in) {
    static char line[MAX_LINE];
    static char *words[MAX_WORDS];
    int expected = ST_OK;
    while (fgets(line, sizeof line, in) != NULL) {
        int argc;
        line_no++;
        if (strchr(line, '\n') == NULL && !feof(in)) die(2, "line longer than %d", MAX_LINE);
        argc = split(line, words);
        if (argc == 0) continue;
        if (strcmp(words[0], "expect-status") == 0) {
            if (argc != 2) die(2, "expect-status needs one status");
            expected = parse_status(words[1]);
            continue;
        }
        cmd_status = ST_OK;
        cmd_fn = NULL;
        run_command(argc, words);
        if (cmd_status != expected)
            die(1, "%s: %s returned %s, expected %s", words[0],
                cmd_fn != NULL ? cmd_fn : "(no FMI call)", status_name(cmd_status),
                status_name(expected));
        expected = ST_OK;
        fflush(stdout);
    }
    if (ferror(in)) die(2, "cannot read the script");
    if (expected != ST_OK) die(2, "expect-status %s at the end of the script",
                               status_name(expected));
}

int main(int argc, char **argv) {
    char path[4096];
    FILE *in = stdin;
    Library lib;
    int status_ok = 1;
    if (argc < 4 || argc > 5) {
        fprintf(stderr, "usage: %s UNZIPDIR MODEL_IDENTIFIER TOKEN [SCRIPT]\n", argv[0]);
        return 2;
    }
    token = argv[3];
#ifdef _WIN32
    /* '\n' stays one byte on stdout and stderr (no CR), as on POSIX */
    _setmode(_fileno(stdout), _O_BINARY);
    _setmode(_fileno(stderr), _O_BINARY);
    snprintf(path, sizeof path, "%s\\binaries\\" PLATFORM "\\%s" SUFFIX, argv[1], argv[2]);
    for (char *c = path; *c != '\0'; c++)
        if (*c == '/') *c = '\\';  /* LoadLibrary wants backslashes */
#if FMI_VERSION == 2
    snprintf(resource_uri, sizeof resource_uri, "file:///%s/resources", argv[1]);
    for (char *c = resource_uri; *c != '\0'; c++)
        if (*c == '\\') *c = '/';  /* a URI: file:///C:/dir/resources */
#else
    snprintf(resource_uri, sizeof resource_uri, "%s\\resources\\", argv[1]);
#endif
#else
    snprintf(path, sizeof path, "%s/binaries/" PLATFORM "/%s" SUFFIX, argv[1], argv[2]);
#if FMI_VERSION == 2
    snprintf(resource_uri, sizeof resource_uri, "file://%s/resources", argv[1]);
#else
    snprintf(resource_uri, sizeof resource_uri, "%s/resources/", argv[1]);
#endif
#endif
    if (argc == 5 && strcmp(argv[4], "-") != 0) {
        in = fopen(argv[4], "r");
        if (in == NULL) {
            fprintf(stderr, "native_host: cannot open %s: %s\n", argv[4], strerror(errno));
            return 2;
        }
    }
    lib = lib_open(path);
    if (lib == NULL) {
        fprintf(stderr, "native_host: " LIB_OPEN_FN " failed: %s\n", lib_error());
        return 3;
    }
    if (!load_api(lib)) return 3;
    if (strcmp(api.GetVersion(), FMI_VERSION == 2 ? "2.0" : "3.0") != 0) {
        fprintf(stderr, "native_host: %s reports FMI version %s\n", path, api.GetVersion());
        return 3;
    }
    run_script(in);
    if (in != stdin) fclose(in);

    /* what the script left: states first (they need their instance), then instances */
    line_no = 0;
    cmd_status = ST_OK;
    cmd_fn = NULL;
    for (int i = 0; i < MAX_INSTANCES; i++)
        if (slots[i].c != NULL) free_instance(i);
    if (cmd_status != ST_OK) {
        fprintf(stderr, "native_host: at exit: %s returned %s\n", cmd_fn,
                status_name(cmd_status));
        status_ok = 0;
    }
    for (int k = 0; k < MAX_STATES; k++) free(states[k].buf);
    if (!keep_loaded && lib_close(lib) != 0) {
        fprintf(stderr, "native_host: " LIB_CLOSE_FN " failed: %s\n", lib_error());
        status_ok = 0;
    }
    return status_ok ? 0 : 1;
}
