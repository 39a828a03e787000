/* FMI 3.0 front-end (Co-Simulation without event mode, and Model Exchange): FMI 3 types
 * in, one call into ftc_instance out. Scheduled Execution and the other optional
 * features are exported (importers such as fmpy resolve every symbol) and answer Error.
 *
 * FMI 3 requires an independent variable, so value reference 0 is "time" (Float64,
 * causality independent) and interface-table row i has value reference i + 1, as in
 * the model descriptions ftcosim.fmubuild.build3 writes. */
#include <stdint.h>
#include <string.h>

#include "fmi3Functions.h"
#include "ftc_instance.h"

#define FLOAT64_TYPES FTC_TYPE_BIT(FTC_REAL)
#define INT32_TYPES FTC_TYPE_BIT(FTC_INTEGER)
/* FMI 3 reads and writes enumerations as Int64 */
#define INT64_TYPES FTC_TYPE_BIT(FTC_ENUMERATION)
#define BOOLEAN_TYPES FTC_TYPE_BIT(FTC_BOOLEAN)
#define NO_TYPES 0u

static fmi3Status status_of(FtcStatus s) {
    switch (s) {
    case FTC_OK: return fmi3OK;
    case FTC_WARNING: return fmi3Warning;
    case FTC_DISCARD: return fmi3Discard;
    default: return fmi3Error;
    }
}

static void sink(const FtcHost *host, FtcStatus s, const char *category, const char *message) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)host->callback;
    if (logger != NULL) logger(host->env, status_of(s), category, message);
}

static const char *identifier(void) {
    return ftc_model.identifier != NULL ? ftc_model.identifier : "FMU";
}

static fmi3Status unsupported(fmi3Instance instance, const char *fn, const char *why) {
    return status_of(ftc_error(instance, "%s: not supported by %s (%s)", fn, identifier(),
                               why));
}

static FtcHost host_of(fmi3String instanceName, fmi3InstanceEnvironment env,
                       fmi3LogMessageCallback logMessage) {
    FtcHost host = {NULL, NULL, NULL, NULL};
    if (logMessage != NULL) {
        host.sink = sink;
        host.callback = (void (*)(void))logMessage;
        host.env = env;
    }
    host.instance_name = instanceName != NULL ? instanceName : "";
    return host;
}

/* Instantiation refused before an instance exists: tell the importer why. */
static fmi3Instance refuse(fmi3String instanceName, fmi3InstanceEnvironment env,
                           fmi3LogMessageCallback logMessage, const char *fn,
                           const char *why) {
    FtcHost host = host_of(instanceName, env, logMessage);
    ftc_host_log(&host, FTC_ERROR, "%s: %s %s", fn, identifier(), why);
    return NULL;
}

static int token_ok(fmi3String instanceName, fmi3InstanceEnvironment env,
                    fmi3LogMessageCallback logMessage, const char *fn, fmi3String token) {
    FtcHost host = host_of(instanceName, env, logMessage);
    if (token != NULL && ftc_model.token != NULL && strcmp(token, ftc_model.token) == 0)
        return 1;
    ftc_host_log(&host, FTC_ERROR, "%s: instantiation token \"%s\" does not match %s's "
                 "\"%s\" (modelDescription.xml and binary from different builds?)", fn,
                 token != NULL ? token : "(null)", identifier(),
                 ftc_model.token != NULL ? ftc_model.token : "(null)");
    return 0;
}

/* ---- common functions ------------------------------------------------------------ */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn,
                               size_t nCategories, const fmi3String categories[]) {
    return status_of(ftc_set_debug_logging(instance, "fmi3SetDebugLogging", loggingOn,
                                           nCategories, categories));
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    static const char fn[] = "fmi3InstantiateModelExchange";
    FtcHost host = host_of(instanceName, instanceEnvironment, logMessage);
    (void)resourcePath;
    (void)visible;
    if (ftc_model.me == NULL)
        return refuse(instanceName, instanceEnvironment, logMessage, fn,
                      "is a Co-Simulation FMU only");
    if (!token_ok(instanceName, instanceEnvironment, logMessage, fn, instantiationToken))
        return NULL;
    return ftc_instance_new(&ftc_model, instanceName, loggingOn, &host, FTC_VRS_TIME_FIRST,
                            FTC_MODEL_EXCHANGE);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    static const char fn[] = "fmi3InstantiateCoSimulation";
    FtcHost host = host_of(instanceName, instanceEnvironment, logMessage);
    /* Early return is a permission, not a duty: we never return early, so any value
     * works; without early return or events the intermediate update is never needed. */
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed)
        return refuse(instanceName, instanceEnvironment, logMessage, fn,
                      "has no event mode (instantiate with eventModeUsed = false)");
    if (!token_ok(instanceName, instanceEnvironment, logMessage, fn, instantiationToken))
        return NULL;
    return ftc_instance_new(&ftc_model, instanceName, loggingOn, &host, FTC_VRS_TIME_FIRST,
                            FTC_CO_SIMULATION);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    return refuse(instanceName, instanceEnvironment, logMessage,
                  "fmi3InstantiateScheduledExecution", "is a Co-Simulation FMU only");
}

void fmi3FreeInstance(fmi3Instance instance) { ftc_instance_free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    static const char fn[] = "fmi3EnterInitializationMode";
    (void)toleranceDefined;  /* fixed-step models: no error control to tune */
    (void)tolerance;
    if (ftc_set_start_time(instance, fn, startTime, stopTimeDefined, stopTime) != FTC_OK)
        return fmi3Error;
    return status_of(ftc_enter_init(instance, fn));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    /* without event mode a Co-Simulation FMU goes straight to step mode, a Model
     * Exchange FMU to event mode */
    return status_of(ftc_exit_init(instance, "fmi3ExitInitializationMode"));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    if (instance != NULL && ftc_interface(instance) == FTC_CO_SIMULATION)
        return unsupported(instance, "fmi3EnterEventMode", "no event mode in Co-Simulation");
    return status_of(ftc_enter_event_mode(instance, "fmi3EnterEventMode"));
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    return status_of(ftc_terminate(instance, "fmi3Terminate"));
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    return status_of(ftc_reset(instance, "fmi3Reset"));
}

/* ---- values ------------------------------------------------------------------------ */

/* Checks every reference before any value moves, so a failed call changes nothing.
 * Every variable is a scalar, so there is exactly one value per reference. */
static fmi3Status check_all(fmi3Instance instance, const char *fn,
                            const fmi3ValueReference vr[], size_t nvr, const void *values,
                            size_t nValues, unsigned types, const char *type_name,
                            FtcAccess access) {
    if (instance == NULL) return fmi3Error;
    if (nValues != nvr)
        return status_of(ftc_error(instance, "%s: nValues = %zu but nValueReferences = %zu "
                                   "(%s has scalar variables only)", fn, nValues, nvr,
                                   identifier()));
    if (nvr == 0) return fmi3OK;
    if (vr == NULL || values == NULL)
        return status_of(ftc_error(instance, "%s: NULL array for %zu value reference(s)", fn,
                                   nvr));
    for (size_t i = 0; i < nvr; i++)
        if (ftc_check_access(instance, fn, vr[i], types, type_name, access) != FTC_OK)
            return fmi3Error;
    return fmi3OK;
}

/* An accessor for a type the model has no variable of: any reference is an error. */
static fmi3Status no_such_type(fmi3Instance instance, const char *fn,
                               const fmi3ValueReference vr[], size_t nvr,
                               const char *type_name) {
    return check_all(instance, fn, vr, nvr, vr, nvr, NO_TYPES, type_name, FTC_GET);
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    fmi3Status st = check_all(instance, "fmi3GetFloat64", valueReferences, nValueReferences,
                              values, nValues, FLOAT64_TYPES, "Float64", FTC_GET);
    for (size_t i = 0; st == fmi3OK && i < nValueReferences; i++)
        values[i] = ftc_get_value(instance, valueReferences[i]);
    return st;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    fmi3Status st = check_all(instance, "fmi3GetInt32", valueReferences, nValueReferences,
                              values, nValues, INT32_TYPES, "Int32", FTC_GET);
    for (size_t i = 0; st == fmi3OK && i < nValueReferences; i++)
        values[i] = (fmi3Int32)ftc_to_integer(ftc_get_value(instance, valueReferences[i]),
                                              INT32_MIN, INT32_MAX);
    return st;
}

fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    fmi3Status st = check_all(instance, "fmi3GetInt64", valueReferences, nValueReferences,
                              values, nValues, INT64_TYPES, "Int64", FTC_GET);
    for (size_t i = 0; st == fmi3OK && i < nValueReferences; i++)
        values[i] = (fmi3Int64)ftc_to_integer(ftc_get_value(instance, valueReferences[i]),
                                              INT64_MIN, INT64_MAX);
    return st;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    fmi3Status st = check_all(instance, "fmi3GetBoolean", valueReferences, nValueReferences,
                              values, nValues, BOOLEAN_TYPES, "Boolean", FTC_GET);
    for (size_t i = 0; st == fmi3OK && i < nValueReferences; i++)
        values[i] = ftc_get_value(instance, valueReferences[i]) != 0.0;
    return st;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[],
                          size_t nValues) {
    fmi3Status st = check_all(instance, "fmi3SetFloat64", valueReferences, nValueReferences,
                              values, nValues, FLOAT64_TYPES, "Float64", FTC_SET);
    for (size_t i = 0; st == fmi3OK && i < nValueReferences; i++)
        ftc_set_value(instance, valueReferences[i], values[i]);
    return st;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    fmi3Status st = check_all(instance, "fmi3SetInt32", valueReferences, nValueReferences,
                              values, nValues, INT32_TYPES, "Int32", FTC_SET);
    for (size_t i = 0; st == fmi3OK && i < nValueReferences; i++)
        ftc_set_value(instance, valueReferences[i], values[i]);
    return st;
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int64 values[], size_t nValues) {
    fmi3Status st = check_all(instance, "fmi3SetInt64", valueReferences, nValueReferences,
                              values, nValues, INT64_TYPES, "Int64", FTC_SET);
    for (size_t i = 0; st == fmi3OK && i < nValueReferences; i++)
        ftc_set_value(instance, valueReferences[i], (double)values[i]);
    return st;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[],
                          size_t nValues) {
    fmi3Status st = check_all(instance, "fmi3SetBoolean", valueReferences, nValueReferences,
                              values, nValues, BOOLEAN_TYPES, "Boolean", FTC_SET);
    for (size_t i = 0; st == fmi3OK && i < nValueReferences; i++)
        ftc_set_value(instance, valueReferences[i], values[i] ? 1.0 : 0.0);
    return st;
}

/* Types no component uses. */

fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float32 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetFloat32", valueReferences, nValueReferences,
                        "Float32");
}

fmi3Status fmi3GetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                       size_t nValueReferences, fmi3Int8 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetInt8", valueReferences, nValueReferences, "Int8");
}

fmi3Status fmi3GetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3UInt8 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetUInt8", valueReferences, nValueReferences, "UInt8");
}

fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int16 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetInt16", valueReferences, nValueReferences, "Int16");
}

fmi3Status fmi3GetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3UInt16 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetUInt16", valueReferences, nValueReferences,
                        "UInt16");
}

fmi3Status fmi3GetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3UInt32 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetUInt32", valueReferences, nValueReferences,
                        "UInt32");
}

fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3UInt64 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetUInt64", valueReferences, nValueReferences,
                        "UInt64");
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetString", valueReferences, nValueReferences,
                        "String");
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetBinary", valueReferences, nValueReferences,
                        "Binary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, "fmi3GetClock", valueReferences, nValueReferences, "Clock");
}

fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float32 values[],
                          size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetFloat32", valueReferences, nValueReferences,
                        "Float32");
}

fmi3Status fmi3SetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                       size_t nValueReferences, const fmi3Int8 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetInt8", valueReferences, nValueReferences, "Int8");
}

fmi3Status fmi3SetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3UInt8 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetUInt8", valueReferences, nValueReferences, "UInt8");
}

fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int16 values[], size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetInt16", valueReferences, nValueReferences, "Int16");
}

fmi3Status fmi3SetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3UInt16 values[],
                         size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetUInt16", valueReferences, nValueReferences,
                        "UInt16");
}

fmi3Status fmi3SetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3UInt32 values[],
                         size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetUInt32", valueReferences, nValueReferences,
                        "UInt32");
}

fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3UInt64 values[],
                         size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetUInt64", valueReferences, nValueReferences,
                        "UInt64");
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3String values[],
                         size_t nValues) {
    (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetString", valueReferences, nValueReferences,
                        "String");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetBinary", valueReferences, nValueReferences,
                        "Binary");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, "fmi3SetClock", valueReferences, nValueReferences, "Clock");
}

/* ---- dependencies and derivatives -------------------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies",
                       "the model description states the dependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies",
                       "the model description states the dependencies");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative",
                       "providesDirectionalDerivatives = false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative",
                       "providesAdjointDerivatives = false");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder = 0");
}

/* ---- FMU states -------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    FtcSnapshot *snap;
    FtcStatus st;
    if (instance == NULL) return fmi3Error;
    if (FMUState == NULL)
        return status_of(ftc_error(instance, "fmi3GetFMUState: FMUState is NULL"));
    snap = *FMUState;
    st = ftc_state_get(instance, "fmi3GetFMUState", &snap);
    if (st == FTC_OK) *FMUState = snap;
    return status_of(st);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return status_of(ftc_state_set(instance, "fmi3SetFMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    FtcSnapshot *snap;
    FtcStatus st;
    if (instance == NULL) return fmi3Error;
    if (FMUState == NULL)
        return status_of(ftc_error(instance, "fmi3FreeFMUState: FMUState is NULL"));
    snap = *FMUState;
    st = ftc_state_free(instance, "fmi3FreeFMUState", &snap);
    if (st == FTC_OK) *FMUState = NULL;
    return status_of(st);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    return status_of(ftc_state_size(instance, "fmi3SerializedFMUStateSize", FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    return status_of(ftc_state_serialize(instance, "fmi3SerializeFMUState", FMUState,
                                         serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    FtcSnapshot *snap = NULL;
    FtcStatus st;
    if (instance == NULL) return fmi3Error;
    if (FMUState == NULL)
        return status_of(ftc_error(instance, "fmi3DeserializeFMUState: FMUState is NULL"));
    st = ftc_state_deserialize(instance, "fmi3DeserializeFMUState", serializedState, size,
                               &snap);
    if (st == FTC_OK) *FMUState = snap;
    return status_of(st);
}

/* ---- configuration, clocks and events: none ----------------------------------------- */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterConfigurationMode", "no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3ExitConfigurationMode", "no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)intervals; (void)qualifiers;
    return no_such_type(instance, "fmi3GetIntervalDecimal", valueReferences,
                        nValueReferences, "Clock");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)counters; (void)resolutions; (void)qualifiers;
    return no_such_type(instance, "fmi3GetIntervalFraction", valueReferences,
                        nValueReferences, "Clock");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance,
                               const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)shifts;
    return no_such_type(instance, "fmi3GetShiftDecimal", valueReferences, nValueReferences,
                        "Clock");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance,
                                const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    return no_such_type(instance, "fmi3GetShiftFraction", valueReferences, nValueReferences,
                        "Clock");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)intervals;
    return no_such_type(instance, "fmi3SetIntervalDecimal", valueReferences,
                        nValueReferences, "Clock");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    return no_such_type(instance, "fmi3SetIntervalFraction", valueReferences,
                        nValueReferences, "Clock");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance,
                               const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)shifts;
    return no_such_type(instance, "fmi3SetShiftDecimal", valueReferences, nValueReferences,
                        "Clock");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance,
                                const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)counters; (void)resolutions;
    return no_such_type(instance, "fmi3SetShiftFraction", valueReferences, nValueReferences,
                        "Clock");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return unsupported(instance, "fmi3EvaluateDiscreteStates",
                       "providesEvaluateDiscreteStates = false");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance,
                                    fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    FtcEvent ev;
    FtcStatus st;
    if (instance == NULL) return fmi3Error;
    if (ftc_interface(instance) == FTC_CO_SIMULATION)
        return unsupported(instance, "fmi3UpdateDiscreteStates",
                           "no event mode in Co-Simulation");
    st = ftc_update_discrete(instance, "fmi3UpdateDiscreteStates", &ev);
    if (st > FTC_WARNING) return status_of(st);
    /* tolerate importers that pass NULL for flags they ignore */
    if (discreteStatesNeedUpdate != NULL) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged != NULL)
        *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged != NULL)
        *valuesOfContinuousStatesChanged = ev.states_changed ? fmi3True : fmi3False;
    if (nextEventTimeDefined != NULL)
        *nextEventTimeDefined = ev.next_defined ? fmi3True : fmi3False;
    if (nextEventTime != NULL) *nextEventTime = ev.next_defined ? ev.next_time : 0.0;
    return status_of(st);
}

/* ---- Model Exchange ------------------------------------------------------------------ */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return status_of(ftc_enter_continuous(instance, "fmi3EnterContinuousTimeMode"));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    FtcStatus st;
    (void)noSetFMUStatePriorToCurrentPoint;  /* snapshots are independent of the past */
    if (instance == NULL) return fmi3Error;
    st = ftc_completed_step(instance, "fmi3CompletedIntegratorStep");
    if (enterEventMode != NULL) *enterEventMode = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    return status_of(st);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    return status_of(ftc_set_time(instance, "fmi3SetTime", time));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    return status_of(ftc_set_states(instance, "fmi3SetContinuousStates", continuousStates,
                                    nContinuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    return status_of(ftc_get_derivatives(instance, "fmi3GetContinuousStateDerivatives",
                                         derivatives, nContinuousStates));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    return status_of(ftc_get_indicators(instance, "fmi3GetEventIndicators", eventIndicators,
                                        nEventIndicators));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    return status_of(ftc_get_states(instance, "fmi3GetContinuousStates", continuousStates,
                                    nContinuousStates));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    return status_of(ftc_get_nominals(instance, "fmi3GetNominalsOfContinuousStates", nominals,
                                      nContinuousStates));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (instance == NULL) return fmi3Error;
    if (nEventIndicators == NULL)
        return status_of(ftc_error(instance, "fmi3GetNumberOfEventIndicators: NULL argument"));
    *nEventIndicators = ftc_n_indicators(instance);
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (instance == NULL) return fmi3Error;
    if (nContinuousStates == NULL)
        return status_of(ftc_error(instance, "fmi3GetNumberOfContinuousStates: NULL argument"));
    *nContinuousStates = ftc_n_states(instance);
    return fmi3OK;
}

/* ---- Co-Simulation ------------------------------------------------------------------ */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    /* only the way back from event mode, which we do not have: exit initialisation
     * mode already lands in step mode */
    return unsupported(instance, "fmi3EnterStepMode", "no event mode");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    FtcStatus st;
    (void)noSetFMUStatePriorToCurrentPoint;  /* snapshots are independent of the past */
    if (instance == NULL) return fmi3Error;
    st = ftc_do_step(instance, "fmi3DoStep", currentCommunicationPoint,
                     communicationStepSize);
    /* tolerate importers that pass NULL for flags they ignore */
    if (eventHandlingNeeded != NULL) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    if (earlyReturn != NULL) *earlyReturn = fmi3False;
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = ftc_time(instance);
    return status_of(st);
}

/* ---- Scheduled Execution: none ------------------------------------------------------ */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition", "Co-Simulation only");
}
