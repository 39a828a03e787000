/* A plain C Model Exchange importer for the tests (tests/test_me_native.py): dlopen an
 * FMU's binary and integrate it with fixed-step explicit Euler on the grid t = k h, with
 * time events (the step is cut at nextEventTime), state events (a sign change of an
 * event indicator at the end of a step) and the event iteration, as fmusim does.
 *
 *   me_host BINARY TOKEN H T_END NX NZ [VR=VALUE ...]
 *
 * VR=VALUE sets a Real (FMI 3: Float64) in initialization mode. Prints one line
 * "t x[0] ... x[NX-1]" (%.17g) after every step, then "events TIME STATE". Compile with
 * -DFMI_VERSION=2 or 3. Exit 1 on any FMI call that does not return OK.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if FMI_VERSION == 2
#include "fmi2Functions.h"
#else
#include "fmi3Functions.h"
#endif

static void *lib;

typedef void (*Fn)(void);

/* ISO C has no object-to-function pointer cast: copy the bits (POSIX makes them alike). */
static Fn sym(const char *name) {
    void *p = dlsym(lib, name);
    Fn f;
    if (p == NULL) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(1);
    }
    memcpy(&f, &p, sizeof f);
    return f;
}

static void check(int status, const char *what) {
    if (status != 0) {
        fprintf(stderr, "%s returned %d\n", what, status);
        exit(1);
    }
}

#define CALL(expr) check((int)(expr), #expr)

#if FMI_VERSION == 2
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)category;
    fprintf(stderr, "[%s %d] %s\n", name, (int)status, message);
}
#else
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    (void)env; (void)category;
    fprintf(stderr, "[%d] %s\n", (int)status, message);
}
#endif

int main(int argc, char **argv) {
    double h, t_end, t = 0.0, next_time = 0.0;
    size_t nx, nz, i;
    double *x, *dx, *z, *z_prev;
    long k, n_steps, time_events = 0, state_events = 0;
    int next_defined = 0;
    if (argc < 7) {
        fprintf(stderr, "usage: me_host BINARY TOKEN H T_END NX NZ [VR=VALUE ...]\n");
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    h = atof(argv[3]);
    t_end = atof(argv[4]);
    nx = (size_t)atol(argv[5]);
    nz = (size_t)atol(argv[6]);
    x = calloc(nx + 1, sizeof *x);
    dx = calloc(nx + 1, sizeof *dx);
    z = calloc(nz + 1, sizeof *z);
    z_prev = calloc(nz + 1, sizeof *z_prev);
    n_steps = (long)(t_end / h + 0.5);
    {
#if FMI_VERSION == 2
        fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
        fmi2Component c = ((fmi2InstantiateTYPE *)sym("fmi2Instantiate"))(
            "me", fmi2ModelExchange, argv[2], "", &cb, fmi2False, fmi2False);
        fmi2EventInfo ev;
#define NEW_DISCRETE()                                                                       \
    do {                                                                                     \
        ev.newDiscreteStatesNeeded = fmi2True;                                               \
        while (ev.newDiscreteStatesNeeded)                                                   \
            CALL(((fmi2NewDiscreteStatesTYPE *)sym("fmi2NewDiscreteStates"))(c, &ev));      \
        next_defined = ev.nextEventTimeDefined;                                              \
        next_time = ev.nextEventTime;                                                        \
    } while (0)
#define VALUES_CHANGED ev.valuesOfContinuousStatesChanged
        if (c == NULL) return 1;
        CALL(((fmi2SetupExperimentTYPE *)sym("fmi2SetupExperiment"))(c, fmi2False, 0.0, 0.0,
                                                                     fmi2False, 0.0));
        CALL(((fmi2EnterInitializationModeTYPE *)sym("fmi2EnterInitializationMode"))(c));
        for (int a = 7; a < argc; a++) {
            fmi2ValueReference vr = (fmi2ValueReference)atol(argv[a]);
            double value = atof(strchr(argv[a], '=') + 1);
            CALL(((fmi2SetRealTYPE *)sym("fmi2SetReal"))(c, &vr, 1, &value));
        }
        CALL(((fmi2ExitInitializationModeTYPE *)sym("fmi2ExitInitializationMode"))(c));
#define ENTER_EVENT() CALL(((fmi2EnterEventModeTYPE *)sym("fmi2EnterEventMode"))(c))
#define ENTER_CONT() \
    CALL(((fmi2EnterContinuousTimeModeTYPE *)sym("fmi2EnterContinuousTimeMode"))(c))
#define GET_X() CALL(((fmi2GetContinuousStatesTYPE *)sym("fmi2GetContinuousStates"))(c, x, nx))
#define SET_X() CALL(((fmi2SetContinuousStatesTYPE *)sym("fmi2SetContinuousStates"))(c, x, nx))
#define GET_DX() CALL(((fmi2GetDerivativesTYPE *)sym("fmi2GetDerivatives"))(c, dx, nx))
#define GET_Z() CALL(((fmi2GetEventIndicatorsTYPE *)sym("fmi2GetEventIndicators"))(c, z, nz))
#define SET_TIME(tt) CALL(((fmi2SetTimeTYPE *)sym("fmi2SetTime"))(c, tt))
#define COMPLETED()                                                                          \
    do {                                                                                     \
        fmi2Boolean enter, term;                                                             \
        CALL(((fmi2CompletedIntegratorStepTYPE *)sym("fmi2CompletedIntegratorStep"))(        \
            c, fmi2True, &enter, &term));                                                    \
    } while (0)
#define FINISH()                                                                             \
    do {                                                                                     \
        CALL(((fmi2TerminateTYPE *)sym("fmi2Terminate"))(c));                                \
        ((fmi2FreeInstanceTYPE *)sym("fmi2FreeInstance"))(c);                                \
    } while (0)
#else
        fmi3Instance c = ((fmi3InstantiateModelExchangeTYPE *)sym(
            "fmi3InstantiateModelExchange"))("me", argv[2], "", fmi3False, fmi3False, NULL,
                                             logger);
        fmi3Boolean need, term, nom, values_changed = fmi3False, defined;
#define NEW_DISCRETE()                                                                       \
    do {                                                                                     \
        need = fmi3True;                                                                     \
        while (need)                                                                         \
            CALL(((fmi3UpdateDiscreteStatesTYPE *)sym("fmi3UpdateDiscreteStates"))(          \
                c, &need, &term, &nom, &values_changed, &defined, &next_time));              \
        next_defined = defined;                                                              \
    } while (0)
#define VALUES_CHANGED values_changed
        if (c == NULL) return 1;
        CALL(((fmi3EnterInitializationModeTYPE *)sym("fmi3EnterInitializationMode"))(
            c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
        for (int a = 7; a < argc; a++) {
            fmi3ValueReference vr = (fmi3ValueReference)atol(argv[a]);
            double value = atof(strchr(argv[a], '=') + 1);
            CALL(((fmi3SetFloat64TYPE *)sym("fmi3SetFloat64"))(c, &vr, 1, &value, 1));
        }
        CALL(((fmi3ExitInitializationModeTYPE *)sym("fmi3ExitInitializationMode"))(c));
#define ENTER_EVENT() CALL(((fmi3EnterEventModeTYPE *)sym("fmi3EnterEventMode"))(c))
#define ENTER_CONT() \
    CALL(((fmi3EnterContinuousTimeModeTYPE *)sym("fmi3EnterContinuousTimeMode"))(c))
#define GET_X() CALL(((fmi3GetContinuousStatesTYPE *)sym("fmi3GetContinuousStates"))(c, x, nx))
#define SET_X() CALL(((fmi3SetContinuousStatesTYPE *)sym("fmi3SetContinuousStates"))(c, x, nx))
#define GET_DX()                                                                             \
    CALL(((fmi3GetContinuousStateDerivativesTYPE *)sym(                                      \
        "fmi3GetContinuousStateDerivatives"))(c, dx, nx))
#define GET_Z() CALL(((fmi3GetEventIndicatorsTYPE *)sym("fmi3GetEventIndicators"))(c, z, nz))
#define SET_TIME(tt) CALL(((fmi3SetTimeTYPE *)sym("fmi3SetTime"))(c, tt))
#define COMPLETED()                                                                          \
    do {                                                                                     \
        fmi3Boolean enter, stop;                                                             \
        CALL(((fmi3CompletedIntegratorStepTYPE *)sym("fmi3CompletedIntegratorStep"))(        \
            c, fmi3True, &enter, &stop));                                                    \
    } while (0)
#define FINISH()                                                                             \
    do {                                                                                     \
        CALL(((fmi3TerminateTYPE *)sym("fmi3Terminate"))(c));                                \
        ((fmi3FreeInstanceTYPE *)sym("fmi3FreeInstance"))(c);                                \
    } while (0)
#endif
        NEW_DISCRETE();  /* the event iteration at t0 */
        ENTER_CONT();
        GET_Z();
        memcpy(z_prev, z, nz * sizeof *z);
        for (k = 1; k <= n_steps;) {
            double t_grid = (double)k * h;  /* the grid t0 + k h, never a running sum */
            double t_next = next_defined && next_time < t_grid ? next_time : t_grid;
            int time_event, state_event = 0;
            GET_X();
            GET_DX();
            for (i = 0; i < nx; i++) x[i] = x[i] + (t_next - t) * dx[i];
            t = t_next;
            SET_TIME(t);
            SET_X();
            GET_Z();
            for (i = 0; i < nz; i++)
                if ((z_prev[i] > 0.0) != (z[i] > 0.0)) state_event = 1;
            COMPLETED();
            time_event = next_defined && t >= next_time;
            if (time_event || state_event) {
                time_events += time_event;
                state_events += state_event;
                ENTER_EVENT();
                NEW_DISCRETE();
                ENTER_CONT();
                if (VALUES_CHANGED) GET_X();
                GET_Z();
            }
            memcpy(z_prev, z, nz * sizeof *z);
            if (t == t_grid) {
                k++;
                printf("%.17g", t);
                for (i = 0; i < nx; i++) printf(" %.17g", x[i]);
                printf("\n");
            }
        }
        printf("events %ld %ld\n", time_events, state_events);
        FINISH();
    }
    free(x);
    free(dx);
    free(z);
    free(z_prev);
    dlclose(lib);
    return 0;
}
