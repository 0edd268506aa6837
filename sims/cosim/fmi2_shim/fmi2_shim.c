/*
 * fmi2_shim.c -- FMI 2.0 co-simulation shim in front of pythonfmu 0.7.0's binary.
 *
 * Installed by sims/cosim/shim.py (install_shim) as binaries/linux64/<id>.so of an FMU; pythonfmu's own
 * binary is renamed to binaries/linux64/<id>_pythonfmu.so next to it. Every exported fmi2*
 * function forwards to the function of the same name in that binary, unless the state machine
 * (1.) refuses the call. On top of that the shim
 *
 *   1. keeps the FMI 2.0 co-simulation state machine (FMI 2.0.4, section 4.2.4, the table of
 *      the functions allowed per state; the same table as the FMU SDK's MASK_* macros) for each
 *      instance: instantiated, initialization mode, step complete, step failed, terminated,
 *      error (and fatal, "dead" below). The table is `allowed[]` (one bit mask of states per
 *      function). A call that is not allowed in the current state returns fmi2Error without
 *      being forwarded, logs ONE line naming the call and the state (e.g. "fmi2DoStep called in
 *      initialization mode (before fmi2ExitInitializationMode); allowed in: step complete") and
 *      puts the instance into the error state, as the FMU SDK does.
 *      The error state: entered by any call that returns fmi2Error (the shim's refusal, or the
 *      slave's error through `_error_code`, 2.). The shim remembers the FIRST error (the first
 *      line of the slave's error message, captured through the logger, 3., else the call that
 *      failed). Allowed then, as the standard allows them: fmi2Reset (back to instantiated),
 *      fmi2FreeInstance, fmi2SetDebugLogging, the getters fmi2Get{Real,Integer,Boolean,String},
 *      fmi2GetDirectionalDerivative, fmi2GetRealOutputDerivatives (values for diagnostics only),
 *      the FMU-state functions (fmi2SetFMUstate to a state saved before the error leaves the
 *      error state, 4.). Two additions to the standard's table, for masters' diagnostics and
 *      clean-up (issue 21): fmi2Get*Status answer in the error state, and fmi2Terminate is
 *      accepted there (forwarded, returns its status, the instance stays in the error state;
 *      the standard allows it only in step complete/failed). Every other call returns
 *      fmi2Error with one log line "... refused: the instance is in the error state since
 *      <first error> ...". fmi2DoStep is never forwarded after an error: no output is
 *      computed (or left at zero) silently after one.
 *      Setters: fmi2Set{Real,Integer,Boolean,String} check every value reference against a
 *      table (one per type, indexed by the value reference: O(1)) of causality, variability and
 *      initial written by install_shim from the FMU's final modelDescription.xml. Allowed, as in
 *      FMI 2.0 (and fmpy's settable_in_* rules): in instantiated, inputs and non-constant
 *      variables with initial exact or approx; in initialization mode, inputs and non-constant
 *      variables with initial exact; in step complete, inputs and tunable parameters; never
 *      anywhere else. (FMI 2.0's note 1 does not name inputs in instantiated; FMI 3.0 and
 *      fmpy do, and SSP parameter bindings are applied there: the shim allows them.) A refused
 *      variable is fmi2Error naming the variable, its causality/variability and the state. An
 *      unknown value reference (or one of another type) in a setter or getter is fmi2Error too
 *      (pythonfmu would raise in a getter, which is fatal, see 2.).
 *      Step rejection: fmi2DoStep returning fmi2Discard with `_error_code` 2 (the slave raised
 *      StepRejected and promises its state is as at the start of the step) keeps the instance
 *      in step complete, so a master may retry with a smaller step; any other fmi2Discard
 *      enters step failed (only getters, status, terminate, reset, FMU state).
 *   2. maps statuses. pythonfmu can only return fmi2Discard (do_step returned False) or
 *      fmi2Fatal (a Python exception escaped). The slave (fmu_common.FmuSlave) catches its
 *      exceptions and publishes why it failed in a local Integer variable `_error_code` (0 ok,
 *      1 error, 2 step rejected: a smaller step may succeed); the shim reads it through the
 *      original fmi2GetInteger (its value reference is in the configuration):
 *        - fmi2DoStep returning fmi2Discard: code 1 -> fmi2Error, 2 -> fmi2Discard (see 1.);
 *        - setters, fmi2Enter/ExitInitializationMode, fmi2Reset, fmi2SetFMUstate returning OK:
 *          code 1 -> fmi2Error (the glue caught an exception in that call);
 *        - getters: the slave may compute outputs in a getter (Initialization Mode, or after an
 *          input was set since the last step); an exception there sets code 1. The shim reads
 *          the code after a getter in initialization mode and in step complete when a setter
 *          ran since the last fmi2DoStep (not in a master's plain get-after-step, the hot
 *          path); code 1 there -> fmi2Error and the error state;
 *        - fmi2Fatal from any call: pythonfmu 0.7.0 has released the instance's Python objects
 *          but keeps dangling pointers to them (any further call, including its fmi2Reset and
 *          fmi2FreeInstance, would use or release them again). The shim returns fmi2Error, marks
 *          the instance dead, answers every later call with fmi2Error without forwarding, and
 *          fmi2FreeInstance frees only the shim's part (the original instance is leaked).
 *      Without an `_error_code` variable (slave not derived from FmuSlave) only the Fatal rule
 *      applies; without a variable table (an older configuration) setters are not checked.
 *   3. logs through the host's logger. The shim gives the original a callback structure of its
 *      own (per instance) whose logger passes the message on to the host's logger with the
 *      host's componentEnvironment, the text as the format with each '%' doubled (pythonfmu
 *      passes Python text as the format: a '%' in it made a host's printf read arguments that
 *      were never passed, a crash seen with fmpy), and records the first line of the first
 *      fmi2Error message of a call (the "first error" of 1.). Error messages (status fmi2Error
 *      and fmi2Fatal) always reach the host, whatever loggingOn says: FMI 2.0 (section 2.1.3)
 *      makes showing a message conditional on loggingOn only for fmi2Discard/fmi2Warning
 *      ("debug mode"), and an error nobody sees is what issue 21 is about. pythonfmu drops ALL
 *      messages when its loggingOn is false, so the original is always instantiated with
 *      loggingOn = fmi2True (and fmi2SetDebugLogging forwarded with fmi2True, categories only
 *      when the host enabled logging); the shim drops the non-error messages when the host
 *      turned logging off. The shim's own messages are errors and are always logged
 *      (category logStatusError). Without a host logger they go to stderr.
 *   4. wraps FMU states: fmi2GetFMUstate returns the shim's own small struct holding
 *      pythonfmu's state and the state-machine state it was taken in, so fmi2SetFMUstate
 *      restores both; the serialized form is that state (one byte) followed by pythonfmu's
 *      bytes. States the host did not free are freed with the instance.
 *   5. loads libpython for hosts that are not Python: if the process has no symbol
 *      Py_IsInitialized, it dlopens (RTLD_NOW | RTLD_GLOBAL) the first loadable of
 *      $CDPR_FCN_LIBPYTHON, $PYTHONFMU_LIBPYTHON, the `libpython` path recorded at build time and
 *      the `libpython_soname` (searched on the library path), before loading the original.
 *      pythonfmu's binary does not link libpython; it needs the Py* symbols in the global scope.
 *      pythonfmu then calls a bare Py_Initialize: a C host must set PYTHONHOME (and PYTHONPATH
 *      for a venv), see sims/cosim/shim.py.
 *   6. works around a pythonfmu 0.7.0 use-after-free at process exit: its static
 *      shared_ptr<PyState> is destroyed by the C++ exit handlers and then assigned again by its
 *      ELF destructor (finalizePythonInterpreter), a double free that aborts C hosts at exit
 *      ("free(): corrupted unsorted chunks", seen with valgrind in Python hosts too). The shim
 *      calls the exported finalizePythonInterpreter from its own atexit handler, which runs
 *      before those exit handlers, so both later see an empty pointer. The shim pins itself
 *      (RTLD_NODELETE) so that the handler runs at exit only, never at dlclose.
 *   7. asks the slave to release what it holds outside Python's memory (sockets, files) before
 *      forwarding fmi2FreeInstance and fmi2Reset: it sets `_error_code` to -1 (the glue's
 *      release request) through the original fmi2SetInteger. pythonfmu then drops its Python
 *      object, which is part of reference cycles (its variables' getters are closures over it),
 *      so its __del__ would run only at Python's next cyclic garbage collection: a socket FMU's
 *      connection would stay open, and its peer busy, long after the host freed it.
 *
 * Threads: the configuration and the variable tables are written once, under load_lock, by the
 * first fmi2Instantiate, and only read afterwards; everything else is per instance. As FMI 2.0
 * requires, a host must not call one instance from two threads at the same time.
 *
 * Configuration: resources/cdpr_fcn_shim.cfg, "key=value" lines written by install_shim:
 *   original=<id>_pythonfmu.so   error_code_vr=<value reference>
 *   libpython=/abs/path/libpython3.X.so.1.0   libpython_soname=libpython3.X.so.1.0
 *   var=<R|I|B|S> <vr> <causality> <variability> <initial> <name>   (one per variable; initial
 *       is the effective one, FMI 2.0 defaults applied, "none" for inputs)
 * It is found at <shim dir>/../../resources/ (dladdr), else through fmuResourceLocation.
 *
 * Build (warning-free): make -C sims/cosim/fmi2_shim, i.e.
 *   cc -O2 -Wall -Wextra -Werror -fPIC -shared -o linux64/fmi2_shim.so fmi2_shim.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- FMI 2.0 types (ABI of fmi2TypesPlatform.h / fmi2FunctionTypes.h, "default" platform) --- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
#define fmi2True 1
#define fmi2False 0
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))
#define CONFIG_NAME "cdpr_fcn_shim.cfg"
#define BUF 4096 /* paths */

/* ---- the original binary's functions, resolved once ---------------------------------------- */
/* X-macro: name, return type, parameter list, argument list. Used for the table and forwarders. */
#define SHIM_FUNCTIONS(X)                                                                        \
    X(fmi2Instantiate, fmi2Component, (fmi2String a, fmi2Type b, fmi2String c, fmi2String d,      \
      const fmi2CallbackFunctions *e, fmi2Boolean f, fmi2Boolean g), (a, b, c, d, e, f, g))       \
    X(fmi2FreeInstance, void, (fmi2Component c), (c))                                            \
    X(fmi2SetDebugLogging, fmi2Status, (fmi2Component c, fmi2Boolean a, size_t b,                \
      const fmi2String d[]), (c, a, b, d))                                                       \
    X(fmi2SetupExperiment, fmi2Status, (fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d, \
      fmi2Boolean e, fmi2Real f), (c, a, b, d, e, f))                                            \
    X(fmi2EnterInitializationMode, fmi2Status, (fmi2Component c), (c))                           \
    X(fmi2ExitInitializationMode, fmi2Status, (fmi2Component c), (c))                            \
    X(fmi2Terminate, fmi2Status, (fmi2Component c), (c))                                         \
    X(fmi2Reset, fmi2Status, (fmi2Component c), (c))                                             \
    X(fmi2GetReal, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], size_t b,        \
      fmi2Real d[]), (c, a, b, d))                                                               \
    X(fmi2GetInteger, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], size_t b,     \
      fmi2Integer d[]), (c, a, b, d))                                                            \
    X(fmi2GetBoolean, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], size_t b,     \
      fmi2Boolean d[]), (c, a, b, d))                                                            \
    X(fmi2GetString, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], size_t b,      \
      fmi2String d[]), (c, a, b, d))                                                             \
    X(fmi2SetReal, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], size_t b,        \
      const fmi2Real d[]), (c, a, b, d))                                                         \
    X(fmi2SetInteger, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], size_t b,     \
      const fmi2Integer d[]), (c, a, b, d))                                                      \
    X(fmi2SetBoolean, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], size_t b,     \
      const fmi2Boolean d[]), (c, a, b, d))                                                      \
    X(fmi2SetString, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], size_t b,      \
      const fmi2String d[]), (c, a, b, d))                                                       \
    X(fmi2GetFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate *a), (c, a))                   \
    X(fmi2SetFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate a), (c, a))                    \
    X(fmi2FreeFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate *a), (c, a))                  \
    X(fmi2SerializedFMUstateSize, fmi2Status, (fmi2Component c, fmi2FMUstate a, size_t *b),     \
      (c, a, b))                                                                                 \
    X(fmi2SerializeFMUstate, fmi2Status, (fmi2Component c, fmi2FMUstate a, fmi2Byte b[],        \
      size_t d), (c, a, b, d))                                                                   \
    X(fmi2DeSerializeFMUstate, fmi2Status, (fmi2Component c, const fmi2Byte a[], size_t b,      \
      fmi2FMUstate *d), (c, a, b, d))                                                            \
    X(fmi2GetDirectionalDerivative, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], \
      size_t b, const fmi2ValueReference d[], size_t e, const fmi2Real f[], fmi2Real g[]),       \
      (c, a, b, d, e, f, g))                                                                     \
    X(fmi2SetRealInputDerivatives, fmi2Status, (fmi2Component c, const fmi2ValueReference a[],  \
      size_t b, const fmi2Integer d[], const fmi2Real e[]), (c, a, b, d, e))                     \
    X(fmi2GetRealOutputDerivatives, fmi2Status, (fmi2Component c, const fmi2ValueReference a[], \
      size_t b, const fmi2Integer d[], fmi2Real e[]), (c, a, b, d, e))                           \
    X(fmi2DoStep, fmi2Status, (fmi2Component c, fmi2Real a, fmi2Real b, fmi2Boolean d),         \
      (c, a, b, d))                                                                              \
    X(fmi2CancelStep, fmi2Status, (fmi2Component c), (c))                                        \
    X(fmi2GetStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind a, fmi2Status *b),      \
      (c, a, b))                                                                                 \
    X(fmi2GetRealStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind a, fmi2Real *b),    \
      (c, a, b))                                                                                 \
    X(fmi2GetIntegerStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind a,               \
      fmi2Integer *b), (c, a, b))                                                                \
    X(fmi2GetBooleanStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind a,               \
      fmi2Boolean *b), (c, a, b))                                                                \
    X(fmi2GetStringStatus, fmi2Status, (fmi2Component c, const fmi2StatusKind a, fmi2String *b),\
      (c, a, b))

#define DECLARE_POINTER(name, ret, params, args) ret(*name) params;
static struct { SHIM_FUNCTIONS(DECLARE_POINTER) } orig;

/* Load state, written once by the first fmi2Instantiate under load_lock. */
static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static int load_attempted;
static int loaded;                      /* 1: orig is complete */
static char load_error[4 * BUF];        /* why loading failed */
static int has_error_vr;                /* the config names the _error_code variable */
static fmi2ValueReference error_vr;
static char cfg_original[NAME_MAX + 1];
static char cfg_libpython[BUF];
static char cfg_soname[NAME_MAX + 1];
static char resource_dir[BUF];          /* from the first fmi2Instantiate, a fallback only */

static void (*orig_finalize)(void);    /* pythonfmu's finalizePythonInterpreter, see 6. */

/* ---- the variable tables (1.): one per FMI type, indexed by value reference ---------------- */
enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING, N_TYPES };
static const char *const type_names[N_TYPES] = {"Real", "Integer", "Boolean", "String"};
enum { C_PARAMETER, C_CALCULATED_PARAMETER, C_INPUT, C_OUTPUT, C_LOCAL, C_INDEPENDENT, N_CAUS };
static const char *const causality_names[N_CAUS] = {"parameter", "calculatedParameter", "input",
                                                    "output",    "local",               "independent"};
enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS, N_VARI };
static const char *const variability_names[N_VARI] = {"constant", "fixed", "tunable", "discrete",
                                                      "continuous"};
enum { I_EXACT, I_APPROX, I_CALCULATED, I_NONE, N_INIT };
static const char *const initial_names[N_INIT] = {"exact", "approx", "calculated", "none"};
#define MAX_VR (1u << 20) /* larger value references are not checked (pythonfmu's are 0..n-1) */

typedef struct {
    char *name; /* NULL: no variable of this type has this value reference */
    unsigned char causality, variability, initial;
} VarInfo;
static VarInfo *vars[N_TYPES];
static size_t n_vars[N_TYPES]; /* table sizes: max value reference + 1 */
static int has_vars;           /* the configuration has a variable table */

static int lookup(const char *const names[], int n, const char *word) {
    for (int i = 0; i < n; ++i)
        if (strcmp(names[i], word) == 0) return i;
    return -1;
}

/* One "var=" line: "<R|I|B|S> <vr> <causality> <variability> <initial> <name>". */
static void add_variable(const char *value) {
    char kind, caus[32], vari[32], init[32];
    unsigned int vr;
    int name_at = 0, t, c, v, i;
    if (sscanf(value, " %c %u %31s %31s %31s %n", &kind, &vr, caus, vari, init, &name_at) < 5 ||
        name_at == 0 || vr >= MAX_VR)
        return;
    t = kind == 'R' ? T_REAL : kind == 'I' ? T_INTEGER : kind == 'B' ? T_BOOLEAN
      : kind == 'S' ? T_STRING : -1;
    c = lookup(causality_names, N_CAUS, caus);
    v = lookup(variability_names, N_VARI, vari);
    i = lookup(initial_names, N_INIT, init);
    if (t < 0 || c < 0 || v < 0 || i < 0) return;
    if (vr >= n_vars[t]) {
        size_t size = n_vars[t] ? n_vars[t] : 16;
        VarInfo *grown;
        while (size <= vr) size *= 2;
        grown = realloc(vars[t], size * sizeof *grown);
        if (grown == NULL) return;
        memset(grown + n_vars[t], 0, (size - n_vars[t]) * sizeof *grown);
        vars[t] = grown;
        n_vars[t] = size;
    }
    if (vars[t][vr].name != NULL) return; /* an alias: the first variable speaks for it */
    vars[t][vr].name = strdup(value + name_at);
    if (vars[t][vr].name == NULL) return;
    vars[t][vr].causality = (unsigned char)c;
    vars[t][vr].variability = (unsigned char)v;
    vars[t][vr].initial = (unsigned char)i;
    has_vars = 1;
}

static const VarInfo *variable(int type, fmi2ValueReference vr) {
    if (vr >= MAX_VR) return NULL;
    if (vr >= n_vars[type] || vars[type][vr].name == NULL) return NULL;
    return &vars[type][vr];
}

/* Read resources/cdpr_fcn_shim.cfg into the cfg_* globals; 0 if it cannot be opened. */
static int read_config(const char *path) {
    char line[BUF + 64];
    FILE *f = fopen(path, "r");
    if (f == NULL) return 0;
    while (fgets(line, sizeof line, f) != NULL) {
        char *eq = strchr(line, '=');
        if (eq == NULL || line[0] == '#') continue;
        *eq = '\0';
        char *value = eq + 1;
        value[strcspn(value, "\r\n")] = '\0';
        if (strcmp(line, "original") == 0)
            snprintf(cfg_original, sizeof cfg_original, "%s", value);
        else if (strcmp(line, "libpython") == 0)
            snprintf(cfg_libpython, sizeof cfg_libpython, "%s", value);
        else if (strcmp(line, "libpython_soname") == 0)
            snprintf(cfg_soname, sizeof cfg_soname, "%s", value);
        else if (strcmp(line, "error_code_vr") == 0 && *value) {
            has_error_vr = 1;
            error_vr = (fmi2ValueReference)strtoul(value, NULL, 10);
        } else if (strcmp(line, "var") == 0)
            add_variable(value);
    }
    fclose(f);
    return 1;
}

/* The tables live as long as the process (the library is pinned); freed at exit for valgrind. */
static void free_tables(void) {
    for (int t = 0; t < N_TYPES; ++t) {
        for (size_t i = 0; i < n_vars[t]; ++i) free(vars[t][i].name);
        free(vars[t]);
        vars[t] = NULL;
        n_vars[t] = 0;
    }
}

/* The folder of this shared object (the FMU's binaries/linux64), without a trailing slash. */
static int own_dir(char *out, size_t size) {
    Dl_info info;
    char real[PATH_MAX]; /* realpath needs PATH_MAX */
    if (!dladdr((void *)&own_dir, &info) || info.dli_fname == NULL) return 0;
    if (realpath(info.dli_fname, real) == NULL) return 0;
    char *slash = strrchr(real, '/');
    if (slash == NULL) return 0;
    *slash = '\0';
    return snprintf(out, size, "%s", real) < (int)size;
}

/* "file:///a/b%20c/" -> "/a/b c" (the resources folder given to fmi2Instantiate). */
static void uri_to_path(const char *uri, char *out, size_t size) {
    size_t n = 0;
    out[0] = '\0';
    if (uri == NULL || strncmp(uri, "file:", 5) != 0) return;
    uri += 5;
    if (strncmp(uri, "//", 2) == 0) {
        uri += 2;
        uri = strchr(uri, '/'); /* skip the (empty or localhost) authority */
        if (uri == NULL) return;
    }
    for (; *uri && n + 1 < size; ++uri) {
        unsigned int byte;
        if (uri[0] == '%' && sscanf(uri + 1, "%2x", &byte) == 1) {
            out[n++] = (char)byte;
            uri += 2;
        } else {
            out[n++] = *uri;
        }
    }
    while (n > 1 && out[n - 1] == '/') --n;
    out[n] = '\0';
}

/* Make the Py* symbols global if the host is not a Python process; 0 (and load_error) if not. */
static int ensure_libpython(void) {
    const char *candidates[4] = {getenv("CDPR_FCN_LIBPYTHON"), getenv("PYTHONFMU_LIBPYTHON"),
                                 cfg_libpython, cfg_soname};
    size_t used = 0;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL) return 1; /* e.g. fmpy, python host */
    used = (size_t)snprintf(load_error, sizeof load_error,
                            "the host process has no Python; could not load libpython from:");
    for (int i = 0; i < 4; ++i) {
        if (candidates[i] == NULL || candidates[i][0] == '\0') continue;
        if (dlopen(candidates[i], RTLD_NOW | RTLD_GLOBAL) != NULL) return 1;
        if (used < sizeof load_error)
            used += (size_t)snprintf(load_error + used, sizeof load_error - used, " %s (%s);",
                                     candidates[i], dlerror());
    }
    if (used < sizeof load_error)
        snprintf(load_error + used, sizeof load_error - used,
                 " set CDPR_FCN_LIBPYTHON to a shared libpython3.X.so");
    return 0;
}

/* Exit handler (see 4. above): release pythonfmu's interpreter state before its statics die. */
static void finalize_at_exit(void) { orig_finalize(); }

/* Keep this library loaded for good, so that an atexit handler in it stays valid. */
static int pin_self(void) {
    Dl_info info;
    if (!dladdr((void *)&pin_self, &info) || info.dli_fname == NULL) return 0;
    return dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE) != NULL;
}

/* Called once, under load_lock: config, libpython, dlopen of the original, dlsym of all. */
static void load(void) {
    char dir[BUF + 32], path[2 * BUF];
    void *handle;
    int have_dir = own_dir(dir, sizeof dir);
    snprintf(path, sizeof path, "%s/../../resources/" CONFIG_NAME, dir);
    if (!(have_dir && read_config(path))) {
        snprintf(path, sizeof path, "%s/" CONFIG_NAME, resource_dir);
        if (!read_config(path)) {
            snprintf(load_error, sizeof load_error, "cannot read the shim configuration %s", path);
            return;
        }
        /* The shim binary was moved away from the FMU: look for the original in the FMU. */
        snprintf(dir, sizeof dir, "%s/../binaries/linux64", resource_dir);
    }
    if (cfg_original[0] == '\0' || strchr(cfg_original, '/') != NULL) {
        snprintf(load_error, sizeof load_error, "bad 'original' entry in %s", path);
        return;
    }
    if (!ensure_libpython()) return;
    snprintf(path, sizeof path, "%s/%s", dir, cfg_original);
    handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL) {
        snprintf(load_error, sizeof load_error, "cannot load %s: %s", path, dlerror());
        return;
    }
    /* Never dlclose: pythonfmu finalizes the interpreter when it is unloaded. */
#define RESOLVE(name, ret, params, args)                                                        \
    *(void **)&orig.name = dlsym(handle, #name);                                                 \
    if (orig.name == NULL) {                                                                     \
        snprintf(load_error, sizeof load_error, "%s does not export " #name, path);              \
        return;                                                                                  \
    }
    SHIM_FUNCTIONS(RESOLVE)
    *(void **)&orig_finalize = dlsym(handle, "finalizePythonInterpreter");
    if (orig_finalize != NULL && pin_self()) atexit(finalize_at_exit);
    atexit(free_tables);
    loaded = 1;
}

/* ---- the state machine (1.) ---------------------------------------------------------------- */
enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT = 1 << 1,          /* initialization mode */
    S_STEP_COMPLETE = 1 << 2, /* slave initialized, no step failed */
    S_STEP_FAILED = 1 << 3,   /* fmi2DoStep returned fmi2Discard (not a step rejection) */
    S_TERMINATED = 1 << 4,
    S_ERROR = 1 << 5,
};
#define S_ANY (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define S_GETTABLE (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
static const char *state_name(int state) {
    switch (state) {
    case S_INSTANTIATED: return "instantiated (before fmi2EnterInitializationMode)";
    case S_INIT: return "initialization mode (before fmi2ExitInitializationMode)";
    case S_STEP_COMPLETE: return "step complete (after fmi2ExitInitializationMode)";
    case S_STEP_FAILED: return "step failed (fmi2DoStep returned fmi2Discard)";
    case S_TERMINATED: return "terminated (after fmi2Terminate)";
    default: return "error";
    }
}
static const char *state_short(int state) {
    switch (state) {
    case S_INSTANTIATED: return "instantiated";
    case S_INIT: return "initialization mode";
    case S_STEP_COMPLETE: return "step complete";
    case S_STEP_FAILED: return "step failed";
    case S_TERMINATED: return "terminated";
    default: return "error";
    }
}

/* The states in which each call is allowed: FMI 2.0.4 section 4.2.4 (co-simulation), the
 * FMU SDK's MASK_* table, plus the two additions in the error state described at the top. */
#define ALLOWED_fmi2SetDebugLogging S_ANY
#define ALLOWED_fmi2SetupExperiment S_INSTANTIATED
#define ALLOWED_fmi2EnterInitializationMode S_INSTANTIATED
#define ALLOWED_fmi2ExitInitializationMode S_INIT
#define ALLOWED_fmi2Terminate (S_STEP_COMPLETE | S_STEP_FAILED | S_ERROR)
#define ALLOWED_fmi2Reset S_ANY
#define ALLOWED_fmi2GetReal S_GETTABLE
#define ALLOWED_fmi2GetInteger S_GETTABLE
#define ALLOWED_fmi2GetBoolean S_GETTABLE
#define ALLOWED_fmi2GetString S_GETTABLE
#define ALLOWED_fmi2SetReal (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define ALLOWED_fmi2SetInteger (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define ALLOWED_fmi2SetBoolean (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define ALLOWED_fmi2SetString (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define ALLOWED_fmi2GetFMUstate S_ANY
#define ALLOWED_fmi2SetFMUstate S_ANY
#define ALLOWED_fmi2FreeFMUstate S_ANY
#define ALLOWED_fmi2SerializedFMUstateSize S_ANY
#define ALLOWED_fmi2SerializeFMUstate S_ANY
#define ALLOWED_fmi2DeSerializeFMUstate S_ANY
#define ALLOWED_fmi2GetDirectionalDerivative S_GETTABLE
#define ALLOWED_fmi2SetRealInputDerivatives (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define ALLOWED_fmi2GetRealOutputDerivatives (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define ALLOWED_fmi2DoStep S_STEP_COMPLETE
#define ALLOWED_fmi2CancelStep 0 /* only while a step is in progress: never (no async steps) */
#define ALLOWED_STATUS (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define ALLOWED_fmi2GetStatus ALLOWED_STATUS
#define ALLOWED_fmi2GetRealStatus ALLOWED_STATUS
#define ALLOWED_fmi2GetIntegerStatus ALLOWED_STATUS
#define ALLOWED_fmi2GetBooleanStatus ALLOWED_STATUS
#define ALLOWED_fmi2GetStringStatus ALLOWED_STATUS

#define FIRST_ERROR 400 /* characters of the first error kept for the refusal messages */

/* A saved FMU state (4.): pythonfmu's and the state machine's. */
typedef struct Saved {
    fmi2FMUstate inner;
    int state;
    struct Saved *prev, *next;
} Saved;

/* One instance: the original component plus what the shim needs for the state machine. */
typedef struct {
    fmi2Component inner;
    const fmi2CallbackFunctions *functions; /* the host's */
    fmi2CallbackFunctions own;              /* given to the original (3.) */
    char *name;
    int dead;        /* a Python exception escaped (pythonfmu returned fmi2Fatal): refuse all */
    int state;       /* S_* */
    int logging_on;  /* the host's loggingOn */
    int set_since_step; /* a setter ran since the last fmi2DoStep: getters may compute (2.) */
    char first_error[FIRST_ERROR];
    char slave_error[FIRST_ERROR]; /* first line of the first error the slave logged in a call */
    Saved *saved;    /* FMU states not yet freed */
} Shim;

/* Pass `text` to the host's logger: the text itself as the format (hosts that do not format,
 * e.g. plain ctypes callbacks, show it as it is) with every '%' doubled, so that a formatting
 * host reads no argument (those show '%', the others "%%"). If the doubled copy cannot be
 * allocated, a text with '%' is dropped rather than risked. Without a host logger: stderr. */
static void host_log(const fmi2CallbackFunctions *f, const char *name, fmi2Status status,
                     const char *category, const char *text) {
    char *escaped = NULL;
    if (f == NULL || f->logger == NULL) {
        fprintf(stderr, "%s: %s\n", name ? name : "fmi2_shim", text);
        return;
    }
    if (strchr(text, '%') != NULL) {
        char *out = escaped = malloc(2 * strlen(text) + 1);
        if (escaped == NULL) return;
        for (const char *in = text; *in; ++in) {
            if (*in == '%') *out++ = '%';
            *out++ = *in;
        }
        *out = '\0';
    }
    f->logger(f->componentEnvironment, name, status, category, escaped ? escaped : text);
    free(escaped);
}

/* The shim's own messages: always errors. */
static void shim_log(const fmi2CallbackFunctions *f, const char *name, const char *message) {
    host_log(f, name, fmi2Error, "logStatusError", message);
}

/* The logger given to the original (3.): remember the first error, pass the text on. The
 * "format" is taken as plain text: pythonfmu 0.7.0 passes every message (Python text, which may
 * contain '%', e.g. a traceback line with "%s") as the format string without arguments, and
 * its binary has no format string of its own, so formatting it would read arguments that were
 * never passed (a crash seen with a socket FMU's error message). */
static void relay_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                         fmi2String category, fmi2String text, ...) {
    Shim *s = env;
    if (s == NULL || text == NULL) return;
    if (status >= fmi2Error && s->slave_error[0] == '\0') {
        size_t len = strcspn(text, "\n");
        if (len >= sizeof s->slave_error) len = sizeof s->slave_error - 1;
        memcpy(s->slave_error, text, len);
        s->slave_error[len] = '\0';
    }
    if (s->logging_on || status >= fmi2Error) host_log(s->functions, name, status, category, text);
}

static void relay_step_finished(fmi2ComponentEnvironment env, fmi2Status status) {
    Shim *s = env;
    if (s != NULL && s->functions != NULL && s->functions->stepFinished != NULL)
        s->functions->stepFinished(s->functions->componentEnvironment, status);
}

/* strncpy that always terminates (truncates long texts). */
static void copy_text(char *dst, size_t size, const char *src) {
    size_t n = strlen(src);
    if (n >= size) n = size - 1;
    memcpy(dst, src, n);
    dst[n] = '\0';
}

/* Enter the error state with `why` as the first error (kept if already in error). */
static void enter_error(Shim *s, const char *why) {
    if (s->state != S_ERROR) copy_text(s->first_error, sizeof s->first_error, why);
    s->state = S_ERROR;
}

/* The slave failed in `function`: its own message (already logged) is the first error. */
static void slave_failed(Shim *s, const char *function) {
    char why[FIRST_ERROR];
    if (s->slave_error[0] != '\0')
        copy_text(why, sizeof why, s->slave_error);
    else
        snprintf(why, sizeof why, "%s returned fmi2Error", function);
    enter_error(s, why);
}

/* A refusal by the shim: fmi2Error, one log line, the error state. */
static fmi2Status refuse(Shim *s, const char *message) {
    shim_log(s->functions, s->name, message);
    enter_error(s, message);
    return fmi2Error;
}

/* "a, b and c" of the states in `mask`. */
static void state_list(int mask, char *out, size_t size) {
    size_t used = 0;
    out[0] = '\0';
    if (mask == 0) {
        snprintf(out, size, "no state of this FMU (it has no asynchronous steps)");
        return;
    }
    for (int bit = 1; bit <= S_ERROR; bit <<= 1) {
        if (!(mask & bit) || used >= size) continue;
        used += (size_t)snprintf(out + used, size - used, "%s%s", used ? ", " : "",
                                 state_short(bit));
    }
}

/* The common start of every call on an instance: 1 if it may be forwarded. */
static int admit(Shim *s, const char *function, int mask, fmi2Status *answer) {
    char message[FIRST_ERROR + 256], states[160];
    *answer = fmi2Error;
    if (s == NULL) return 0;
    if (s->dead) {
        snprintf(message, sizeof message,
                 "fmi2_shim: %s refused: a Python exception escaped this instance earlier; free it",
                 function);
        shim_log(s->functions, s->name, message);
        return 0;
    }
    s->slave_error[0] = '\0';
    if (s->state & mask) return 1;
    if (s->state == S_ERROR) {
        snprintf(message, sizeof message,
                 "fmi2_shim: %s refused: the instance is in the error state since: %s (call "
                 "fmi2Reset or fmi2FreeInstance; getters answer for diagnostics only)",
                 function, s->first_error);
        shim_log(s->functions, s->name, message);
        return 0;
    }
    state_list(mask, states, sizeof states);
    snprintf(message, sizeof message, "fmi2_shim: %s called in state %s; allowed in: %s",
             function, state_name(s->state), states);
    refuse(s, message);
    return 0;
}

/* The slave's _error_code (0 ok, 1 error, 2 step rejected), -1 if unknown or unreadable.
 * Never called on a dead instance: its Python objects are gone (see finish). */
static int error_code(Shim *s) {
    fmi2Integer code = 0;
    if (!has_error_vr) return -1;
    if (orig.fmi2GetInteger(s->inner, &error_vr, 1, &code) != fmi2OK) return -1;
    return code;
}

/* Map the status of a forwarded call (2.). fmi2Fatal: the instance becomes dead, the shim
 * answers fmi2Error and never calls the original for it again. fmi2Error: the error state.
 * Only when `check` is set (calls that ran glue code) and the call otherwise succeeded is
 * _error_code consulted. */
static fmi2Status finish(Shim *s, const char *function, fmi2Status status, int check) {
    if (status == fmi2Fatal) {
        s->dead = 1;
        shim_log(s->functions, s->name,
                 "fmi2_shim: a Python exception escaped the slave (see the fatal message before); "
                 "pythonfmu has released this instance's Python objects, so it is reported as "
                 "fmi2Error and only fmi2FreeInstance is accepted from now on (other instances "
                 "are not affected)");
        return fmi2Error;
    }
    if (status == fmi2Error || (check && status <= fmi2Discard && s->state != S_ERROR &&
                                error_code(s) == 1)) {
        slave_failed(s, function);
        return fmi2Error;
    }
    return status;
}

/* The glue's release request (point 7 above); a dead instance has no Python objects left. */
static void release(Shim *s) {
    fmi2Integer request = -1;
    if (!has_error_vr || s->dead) return;
    (void)orig.fmi2SetInteger(s->inner, &error_vr, 1, &request);
}

/* Every value reference must name a variable of `type` (getters and setters). */
static int known_refs(Shim *s, const char *function, int type, const fmi2ValueReference vr[],
                      size_t nvr) {
    char message[256];
    if (!has_vars) return 1;
    if (nvr > 0 && vr == NULL) {
        refuse(s, "fmi2_shim: NULL value reference array");
        return 0;
    }
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= MAX_VR || variable(type, vr[i]) != NULL) continue;
        snprintf(message, sizeof message,
                 "fmi2_shim: %s: no %s variable has the value reference %u", function,
                 type_names[type], vr[i]);
        refuse(s, message);
        return 0;
    }
    return 1;
}

/* Why `v` cannot be set in `state`, or NULL if it can (FMI 2.0 section 4.2.4, notes 1-3). */
static const char *not_settable(const VarInfo *v, int state) {
    int input = v->causality == C_INPUT, constant = v->variability == V_CONSTANT;
    if (input) return NULL;
    if (constant) return "a constant cannot be set";
    switch (state) {
    case S_INSTANTIATED:
        if (v->initial == I_EXACT || v->initial == I_APPROX) return NULL;
        break;
    case S_INIT:
        if (v->initial == I_EXACT) return NULL;
        if (v->initial == I_APPROX) return "a variable with initial=approx can be set only "
                                           "before fmi2EnterInitializationMode";
        break;
    case S_STEP_COMPLETE:
        if (v->causality == C_PARAMETER && v->variability == V_TUNABLE) return NULL;
        if (v->causality == C_PARAMETER) return "a fixed parameter can be set only before "
                                                "fmi2ExitInitializationMode";
        break;
    default:
        break;
    }
    if (v->causality == C_OUTPUT) return "an output is computed by the FMU, a master cannot set it";
    if (v->initial == I_CALCULATED) return "the FMU computes it (initial=calculated)";
    return "only inputs and tunable parameters can be set after fmi2ExitInitializationMode";
}

/* Setters: every value reference known and settable in the current state. */
static int settable(Shim *s, const char *function, int type, const fmi2ValueReference vr[],
                    size_t nvr) {
    char message[FIRST_ERROR];
    if (!known_refs(s, function, type, vr, nvr)) return 0;
    if (!has_vars) return 1;
    for (size_t i = 0; i < nvr; ++i) {
        const VarInfo *v = variable(type, vr[i]);
        const char *why = v ? not_settable(v, s->state) : NULL;
        if (why == NULL) continue;
        snprintf(message, sizeof message,
                 "fmi2_shim: %s of '%s' (value reference %u; causality %s, variability %s) "
                 "refused in state %s: %s",
                 function, v->name, vr[i], causality_names[v->causality],
                 variability_names[v->variability], state_short(s->state), why);
        refuse(s, message);
        return 0;
    }
    return 1;
}

/* Free every saved state of an instance that the host did not free (at fmi2FreeInstance). */
static void free_saved(Shim *s) {
    while (s->saved != NULL) {
        Saved *next = s->saved->next;
        if (!s->dead) (void)orig.fmi2FreeFMUstate(s->inner, &s->saved->inner);
        free(s->saved);
        s->saved = next;
    }
}

static Saved *new_saved(Shim *s, fmi2FMUstate inner, int state) {
    Saved *w = calloc(1, sizeof *w);
    if (w == NULL) return NULL;
    w->inner = inner;
    w->state = state;
    w->next = s->saved;
    if (s->saved) s->saved->prev = w;
    s->saved = w;
    return w;
}

static void drop_saved(Shim *s, Saved *w) {
    if (w->prev) w->prev->next = w->next;
    else s->saved = w->next;
    if (w->next) w->next->prev = w->prev;
    free(w);
}

/* ---- exported FMI functions ---------------------------------------------------------------- */
#define SHIM(c) ((Shim *)(c))
/* Start of a call on instance `c`: refuse (return the answer) unless allowed in its state. */
#define BEGIN(fn)                                                                               \
    Shim *s = SHIM(c);                                                                           \
    fmi2Status answer_;                                                                          \
    if (!admit(s, #fn, ALLOWED_##fn, &answer_)) return answer_

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                     fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    Shim *s;
    pthread_mutex_lock(&load_lock);
    if (!load_attempted) {
        load_attempted = 1;
        uri_to_path(fmuResourceLocation, resource_dir, sizeof resource_dir);
        load();
    }
    pthread_mutex_unlock(&load_lock);
    if (!loaded) {
        shim_log(functions, instanceName, load_error);
        return NULL;
    }
    s = calloc(1, sizeof *s);
    if (s == NULL) return NULL;
    s->functions = functions;
    s->logging_on = loggingOn != 0;
    s->state = S_INSTANTIATED;
    s->name = strdup(instanceName ? instanceName : "");
    if (functions != NULL) {
        s->own.logger = relay_logger;
        s->own.allocateMemory = functions->allocateMemory;
        s->own.freeMemory = functions->freeMemory;
        s->own.stepFinished = functions->stepFinished ? relay_step_finished : NULL;
        s->own.componentEnvironment = s;
    }
    /* always loggingOn for the original: pythonfmu would drop the errors too (3.) */
    s->inner = orig.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                    functions ? &s->own : NULL, visible, fmi2True);
    if (s->inner == NULL || s->name == NULL) {
        if (s->inner != NULL) orig.fmi2FreeInstance(s->inner);
        free(s->name);
        free(s);
        return NULL;
    }
    return s;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Shim *s = SHIM(c);
    if (s == NULL) return;
    /* A dead instance is leaked on purpose: pythonfmu would release its objects a second time. */
    free_saved(s);
    if (!s->dead) {
        release(s);
        orig.fmi2FreeInstance(s->inner);
    }
    free(s->name);
    free(s);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                                      const fmi2String categories[]) {
    BEGIN(fmi2SetDebugLogging);
    s->logging_on = loggingOn != 0;
    return finish(s, "fmi2SetDebugLogging",
                  orig.fmi2SetDebugLogging(s->inner, fmi2True, loggingOn ? n : 0,
                                           loggingOn ? categories : NULL),
                  0);
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                      fmi2Real tolerance, fmi2Real startTime,
                                      fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN(fmi2SetupExperiment);
    return finish(s, "fmi2SetupExperiment",
                  orig.fmi2SetupExperiment(s->inner, toleranceDefined, tolerance, startTime,
                                           stopTimeDefined, stopTime),
                  1);
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    fmi2Status status;
    BEGIN(fmi2EnterInitializationMode);
    status = finish(s, "fmi2EnterInitializationMode", orig.fmi2EnterInitializationMode(s->inner),
                    1);
    if (status <= fmi2Warning) s->state = S_INIT;
    return status;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    fmi2Status status;
    BEGIN(fmi2ExitInitializationMode);
    status = finish(s, "fmi2ExitInitializationMode", orig.fmi2ExitInitializationMode(s->inner), 1);
    if (status <= fmi2Warning) s->state = S_STEP_COMPLETE;
    else if (status != fmi2Error && !s->dead) /* Discard from initialization: cannot go on */
        slave_failed(s, "fmi2ExitInitializationMode"), status = fmi2Error;
    s->set_since_step = 0;
    return status;
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) {
    fmi2Status status;
    BEGIN(fmi2Terminate);
    /* accepted in the error state (see 1.): forwarded, the instance stays in error */
    if (s->state == S_ERROR) return finish(s, "fmi2Terminate", orig.fmi2Terminate(s->inner), 0);
    status = finish(s, "fmi2Terminate", orig.fmi2Terminate(s->inner), 0);
    if (status <= fmi2Warning) s->state = S_TERMINATED;
    return status;
}

/* A new Python instance: code 0 unless its constructor failed. The old one releases first. */
EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    fmi2Status status;
    BEGIN(fmi2Reset);
    release(s);
    s->state = S_INSTANTIATED;
    s->set_since_step = 0;
    s->first_error[0] = '\0';
    status = finish(s, "fmi2Reset", orig.fmi2Reset(s->inner), 1);
    return status;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    fmi2Status status;
    BEGIN(fmi2DoStep);
    s->set_since_step = 0;
    status = orig.fmi2DoStep(s->inner, t, h, noSetPrior);
    if (status == fmi2Discard) {
        int code = error_code(s);
        if (code == 1) {
            slave_failed(s, "fmi2DoStep");
            return fmi2Error;
        }
        if (code != 2) s->state = S_STEP_FAILED; /* 2: rejected, state as before the step */
        return fmi2Discard;
    }
    return finish(s, "fmi2DoStep", status, 0);
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN(fmi2CancelStep);
    return finish(s, "fmi2CancelStep", orig.fmi2CancelStep(s->inner), 0);
}

/* Getters: unknown value references refused; _error_code read where the getter may compute. */
#define GETTER(fn, type, ctype)                                                                 \
    EXPORT fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,            \
                         ctype value[]) {                                                        \
        int check;                                                                               \
        BEGIN(fn);                                                                               \
        if (!known_refs(s, #fn, type, vr, nvr)) return fmi2Error;                                \
        check = s->state == S_INIT || (s->state == S_STEP_COMPLETE && s->set_since_step);        \
        return finish(s, #fn, orig.fn(s->inner, vr, nvr, value), check);                         \
    }
GETTER(fmi2GetReal, T_REAL, fmi2Real)
GETTER(fmi2GetInteger, T_INTEGER, fmi2Integer)
GETTER(fmi2GetBoolean, T_BOOLEAN, fmi2Boolean)
GETTER(fmi2GetString, T_STRING, fmi2String)

/* Setters: every variable settable in the current state (1.), then the glue's verdict (2.). */
#define SETTER(fn, type, ctype)                                                                 \
    EXPORT fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,            \
                         const ctype value[]) {                                                  \
        BEGIN(fn);                                                                               \
        if (!settable(s, #fn, type, vr, nvr)) return fmi2Error;                                  \
        s->set_since_step = 1;                                                                   \
        return finish(s, #fn, orig.fn(s->inner, vr, nvr, value), 1);                             \
    }
SETTER(fmi2SetReal, T_REAL, fmi2Real)
SETTER(fmi2SetInteger, T_INTEGER, fmi2Integer)
SETTER(fmi2SetBoolean, T_BOOLEAN, fmi2Boolean)
SETTER(fmi2SetString, T_STRING, fmi2String)

/* ---- FMU state (4.) ------------------------------------------------------------------------ */
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Saved *w;
    fmi2FMUstate inner;
    fmi2Status status;
    BEGIN(fmi2GetFMUstate);
    if (FMUstate == NULL) return refuse(s, "fmi2_shim: fmi2GetFMUstate: FMUstate is NULL");
    w = *FMUstate; /* non-NULL: store into this state (FMI 2.0) */
    inner = w ? w->inner : NULL;
    status = finish(s, "fmi2GetFMUstate", orig.fmi2GetFMUstate(s->inner, &inner), 0);
    if (status > fmi2Warning) return status;
    if (w == NULL && (w = new_saved(s, inner, s->state)) == NULL) {
        (void)orig.fmi2FreeFMUstate(s->inner, &inner);
        return refuse(s, "fmi2_shim: fmi2GetFMUstate: out of memory");
    }
    w->inner = inner;
    w->state = s->state;
    *FMUstate = w;
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Saved *w = FMUstate;
    int before;
    fmi2Status status;
    BEGIN(fmi2SetFMUstate);
    if (w == NULL) return refuse(s, "fmi2_shim: fmi2SetFMUstate: FMUstate is NULL");
    before = s->state;
    status = orig.fmi2SetFMUstate(s->inner, w->inner);
    if (status == fmi2Fatal) return finish(s, "fmi2SetFMUstate", status, 0);
    /* the slave restores its own error state with its variables: ask it in every state */
    if (status == fmi2Error || (status <= fmi2Discard && error_code(s) == 1)) {
        slave_failed(s, "fmi2SetFMUstate");
        return fmi2Error;
    }
    if (w->state == S_ERROR) {
        if (before != S_ERROR)
            snprintf(s->first_error, sizeof s->first_error,
                     "fmi2SetFMUstate restored a state saved in the error state");
    } else {
        s->first_error[0] = '\0';
    }
    s->state = w->state;
    s->set_since_step = 0;
    return status;
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Saved *w;
    fmi2Status status;
    BEGIN(fmi2FreeFMUstate);
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    w = *FMUstate;
    status = finish(s, "fmi2FreeFMUstate", orig.fmi2FreeFMUstate(s->inner, &w->inner), 0);
    drop_saved(s, w);
    *FMUstate = NULL;
    return status;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate,
                                             size_t *size) {
    Saved *w = FMUstate;
    fmi2Status status;
    BEGIN(fmi2SerializedFMUstateSize);
    if (w == NULL || size == NULL)
        return refuse(s, "fmi2_shim: fmi2SerializedFMUstateSize: NULL argument");
    status = finish(s, "fmi2SerializedFMUstateSize",
                    orig.fmi2SerializedFMUstateSize(s->inner, w->inner, size), 0);
    if (status <= fmi2Warning) *size += 1; /* the state-machine byte */
    return status;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                        fmi2Byte bytes[], size_t size) {
    Saved *w = FMUstate;
    BEGIN(fmi2SerializeFMUstate);
    if (w == NULL || bytes == NULL || size < 1)
        return refuse(s, "fmi2_shim: fmi2SerializeFMUstate: NULL argument or size 0");
    bytes[0] = (fmi2Byte)w->state;
    return finish(s, "fmi2SerializeFMUstate",
                  orig.fmi2SerializeFMUstate(s->inner, w->inner, bytes + 1, size - 1), 0);
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *FMUstate) {
    fmi2FMUstate inner = NULL;
    fmi2Status status;
    int state;
    Saved *w;
    BEGIN(fmi2DeSerializeFMUstate);
    if (bytes == NULL || FMUstate == NULL || size < 1)
        return refuse(s, "fmi2_shim: fmi2DeSerializeFMUstate: NULL argument or size 0");
    state = (unsigned char)bytes[0];
    if (state == 0 || (state & ~S_ANY) || (state & (state - 1)))
        return refuse(s, "fmi2_shim: fmi2DeSerializeFMUstate: not a state serialized by this FMU");
    status = finish(s, "fmi2DeSerializeFMUstate",
                    orig.fmi2DeSerializeFMUstate(s->inner, bytes + 1, size - 1, &inner), 0);
    if (status > fmi2Warning) return status;
    if ((w = new_saved(s, inner, state)) == NULL) {
        (void)orig.fmi2FreeFMUstate(s->inner, &inner);
        return refuse(s, "fmi2_shim: fmi2DeSerializeFMUstate: out of memory");
    }
    *FMUstate = w;
    return status;
}

/* ---- the rest: forwarded in the allowed states -------------------------------------------- */
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[],
                                               size_t b, const fmi2ValueReference d[], size_t e,
                                               const fmi2Real f[], fmi2Real g[]) {
    BEGIN(fmi2GetDirectionalDerivative);
    return finish(s, "fmi2GetDirectionalDerivative",
                  orig.fmi2GetDirectionalDerivative(s->inner, a, b, d, e, f, g), 0);
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference a[],
                                              size_t b, const fmi2Integer d[],
                                              const fmi2Real e[]) {
    BEGIN(fmi2SetRealInputDerivatives);
    return finish(s, "fmi2SetRealInputDerivatives",
                  orig.fmi2SetRealInputDerivatives(s->inner, a, b, d, e), 0);
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference a[],
                                               size_t b, const fmi2Integer d[], fmi2Real e[]) {
    BEGIN(fmi2GetRealOutputDerivatives);
    return finish(s, "fmi2GetRealOutputDerivatives",
                  orig.fmi2GetRealOutputDerivatives(s->inner, a, b, d, e), 0);
}

#define STATUS_GETTER(fn, ctype)                                                                \
    EXPORT fmi2Status fn(fmi2Component c, const fmi2StatusKind kind, ctype *value) {            \
        BEGIN(fn);                                                                               \
        return finish(s, #fn, orig.fn(s->inner, kind, value), 0);                                \
    }
STATUS_GETTER(fmi2GetStatus, fmi2Status)
STATUS_GETTER(fmi2GetRealStatus, fmi2Real)
STATUS_GETTER(fmi2GetIntegerStatus, fmi2Integer)
STATUS_GETTER(fmi2GetBooleanStatus, fmi2Boolean)
STATUS_GETTER(fmi2GetStringStatus, fmi2String)
