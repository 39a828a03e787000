/* A minimal FMI 2.0 co-simulation host, as any C or C++ tool has one: dlopen the FMU's
 * binary, instantiate, initialise, step, read outputs, free. No Python involved here;
 * a pythonfmu binary still needs libpython, which the caller preloads.
 *
 * usage: fmu_host UNZIPDIR MODEL_IDENTIFIER GUID STEP N_STEPS VR [VR ...]
 * prints "t v1 v2 ..." after the last step, exit code 0 on success.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%s|%d|%s] ", instance, (int)status, category);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define LOAD(name)                                                                 \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                            \
    if (!name) { fprintf(stderr, "missing symbol %s\n", #name); return 3; }

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: %s UNZIPDIR MODEL_IDENTIFIER GUID STEP N_STEPS VR...\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *mid = argv[2], *guid = argv[3];
    double h = atof(argv[4]);
    long n = atol(argv[5]);
    size_t nvr = (size_t)(argc - 6);
    fmi2ValueReference *vr = calloc(nvr, sizeof *vr);
    fmi2Real *val = calloc(nvr, sizeof *val);
    for (size_t i = 0; i < nvr; i++) vr[i] = (fmi2ValueReference)atol(argv[6 + i]);

    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, mid);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 3; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal)
    LOAD(fmi2Terminate) LOAD(fmi2FreeInstance) LOAD(fmi2GetVersion)

    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("host", fmi2CoSimulation, guid, uri, &cb, fmi2False,
                                      fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 4; }
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK) {
        fprintf(stderr, "initialisation failed\n");
        return 5;
    }
    for (long k = 0; k < n; k++) {
        /* t_k = k h on the fixed grid, not a running sum */
        if (fmi2DoStep(c, (double)k * h, h, fmi2True) != fmi2OK) {
            fprintf(stderr, "fmi2DoStep failed at step %ld\n", k);
            return 6;
        }
    }
    if (fmi2GetReal(c, vr, nvr, val) != fmi2OK) { fprintf(stderr, "fmi2GetReal failed\n"); return 7; }
    printf("%s %.17g", fmi2GetVersion(), (double)n * h);
    for (size_t i = 0; i < nvr; i++) printf(" %.17g", val[i]);
    printf("\n");
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    free(vr);
    free(val);
    /* Not return/exit: pythonfmu 0.7.0's library frees its interpreter guard twice among
     * the exit handlers (ftcosim/master/process_exit.py), which aborts a process now and
     * then ("free(): corrupted unsorted chunks", measured in CI) after every FMI call has
     * returned. This host checks the calls; C99's _Exit skips those handlers. */
    fflush(stdout);
    fflush(stderr);
    _Exit(0);
}
