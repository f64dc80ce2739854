/*
 * Native front of the valve FMU: the library binaries/linux64/<modelIdentifier>.so.
 *
 * pythonfmu 0.7.0's binary runs the Python slave, but on its own it
 *  - needs a host that has loaded libpython (else: "undefined symbol: _Py_NoneStruct"), and
 *    then takes its standard library from whichever python3 is first on PATH;
 *  - returns fmi2OK from every call whose Python method returns, so a refused value cannot
 *    give the fmi2Error or fmi2Discard the standard asks for;
 *  - passes messages to the host's logger as format strings ('%' crashes printf loggers);
 *  - does not check the GUID, crashes on some resource URIs and call sequences;
 *  - frees a static at exit and then uses it (finalizePythonInterpreter).
 * This front is the library the host loads. It loads a shared libpython when the host has
 * none (RTLD_GLOBAL, with the home that belongs to it), then pythonfmu's binary (renamed
 * PV_INNER_LIBRARY, beside this file), and forwards every FMI 2.0 co-simulation function
 * to it after the checks the standard asks for. It knows nothing of the valve:
 *
 *  - State machine: FMI 2.0 co-simulation (section 4.2.4); a call that is not allowed in the
 *    present state returns fmi2Error with a message and never reaches pythonfmu's binary.
 *  - Statuses: the Python slave reports a refused value or call by logging it with the
 *    status the call must return; the worst status logged during a call (or returned by
 *    pythonfmu) is the call's status. fmi2Error puts the instance into the error state, from
 *    which fmi2SetFMUstate (a valid state), fmi2Reset and fmi2FreeInstance lead out.
 *  - Logging: categories (PV_CATEGORIES) filtered as fmi2Instantiate's loggingOn and
 *    fmi2SetDebugLogging ask; errors and warnings are logged unless switched off; every
 *    message is escaped for printf-style loggers ('%' -> "%%").
 *  - FMU states carry the FMI state they were taken in and, serialized, this FMU's GUID.
 *  - Rest: when the slave logs PV_REST_CATEGORY at the end of a step, it rests and stays at
 *    rest, with outputs that do not change, as long as no value is set to something new.
 *    Until then the front completes fmi2DoStep itself (no call into Python); before any
 *    call that changes or reads the slave's state it hands the elapsed time to the slave
 *    in one step. Setting a Real to the value it already has changes nothing and is not
 *    forwarded. (The contract is documented in the slave, fmu_src/poppet_valve.py.)
 *
 * Build (valve_tools.build): cc -shared -fPIC -fvisibility=hidden -I<FMI 2.0 headers>
 *   -DPV_GUID=... -DPV_BUILD_LIBPYTHON=... -DPV_INNER_LIBRARY=... valve_front.c -ldl -lpthread
 */

#define _GNU_SOURCE
#include <ctype.h>
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi2Functions.h"

#ifndef PV_GUID
#error "PV_GUID (the modelDescription's guid) must be defined"
#endif
#ifndef PV_INNER_LIBRARY
#define PV_INNER_LIBRARY "pythonfmu-export.so"
#endif
#ifndef PV_BUILD_LIBPYTHON
#define PV_BUILD_LIBPYTHON ""
#endif
#define PV_LIBPYTHON_ENV "POPPET_VALVE_LIBPYTHON"
#define PV_REST_CATEGORY "valveFrontRest" /* private: the slave's "I rest" (never shown) */
#define PV_KNOWN_MAX 4096                 /* value references whose last value is kept */
#define PV_TIME_TOLERANCE 1e-9            /* relative, as the slave's own check */
#define PV_MIN_MINOR 9 /* Python 3.9 or newer runs the slave */
#define PV_MAX_MINOR 20

/* ---------------------------------------------------------------------------------------
 * Messages
 * ------------------------------------------------------------------------------------- */

enum { CAT_EVENTS = 1, CAT_WARNING = 2, CAT_DISCARD = 4, CAT_ERROR = 8, CAT_FATAL = 16 };
static const struct { const char *name; unsigned bit; } PV_CATEGORIES[] = {
    {"logEvents", CAT_EVENTS},           {"logStatusWarning", CAT_WARNING},
    {"logStatusDiscard", CAT_DISCARD},   {"logStatusError", CAT_ERROR},
    {"logStatusFatal", CAT_FATAL},
};
#define N_CATEGORIES (sizeof PV_CATEGORIES / sizeof PV_CATEGORIES[0])
#define CAT_ALL (CAT_EVENTS | CAT_WARNING | CAT_DISCARD | CAT_ERROR | CAT_FATAL)
#define CAT_ALWAYS (CAT_WARNING | CAT_DISCARD | CAT_ERROR | CAT_FATAL)

static unsigned category_bit(const char *category, fmi2Status status) {
    if (category && *category)
        for (size_t i = 0; i < N_CATEGORIES; i++)
            if (strcmp(category, PV_CATEGORIES[i].name) == 0) return PV_CATEGORIES[i].bit;
    switch (status) { /* unknown or no category: by status */
    case fmi2OK: return CAT_EVENTS;
    case fmi2Warning: return CAT_WARNING;
    case fmi2Discard: return CAT_DISCARD;
    case fmi2Fatal: return CAT_FATAL;
    default: return CAT_ERROR;
    }
}

static const char *category_name(unsigned bit) {
    for (size_t i = 0; i < N_CATEGORIES; i++)
        if (PV_CATEGORIES[i].bit == bit) return PV_CATEGORIES[i].name;
    return "logStatusError";
}

/* Call the host's logger with `text` as a format string that prints `text` itself. */
static void host_log(const fmi2CallbackFunctions *host, const char *instance, fmi2Status status,
                     unsigned category, const char *text) {
    if (!host || !host->logger) return;
    size_t n = 0;
    for (const char *p = text; *p; p++) n += (*p == '%') ? 2 : 1;
    char *escaped = malloc(n + 1);
    if (!escaped) return;
    char *q = escaped;
    for (const char *p = text; *p; p++) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    host->logger(host->componentEnvironment, instance ? instance : "", status,
                 category_name(category), escaped);
    free(escaped);
}

static void host_logf(const fmi2CallbackFunctions *host, const char *instance, fmi2Status status,
                      const char *format, ...) {
    char text[16384];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    host_log(host, instance, status, category_bit(NULL, status), text);
}

/* ---------------------------------------------------------------------------------------
 * Loading: libpython (if the host has none), then pythonfmu's binary
 * ------------------------------------------------------------------------------------- */

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *getReal;
    fmi2GetIntegerTYPE *getInteger;
    fmi2GetBooleanTYPE *getBoolean;
    fmi2GetStringTYPE *getString;
    fmi2SetRealTYPE *setReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2SetBooleanTYPE *setBoolean;
    fmi2SetStringTYPE *setString;
    fmi2GetFMUstateTYPE *getFMUstate;
    fmi2SetFMUstateTYPE *setFMUstate;
    fmi2FreeFMUstateTYPE *freeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *serializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *serializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *deSerializeFMUstate;
    fmi2DoStepTYPE *doStep;
} Inner;

static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static Inner inner;
static void *inner_handle;
static char python_description[PATH_MAX + 64];

typedef int (*IntFunction)(void);
typedef const char *(*StringFunction)(void);

/* Directory of this library (for pythonfmu's binary beside it). */
static int own_directory(char *out, size_t size) {
    Dl_info info;
    if (!dladdr((void *)&own_directory, &info) || !info.dli_fname) return 0;
    char real[PATH_MAX];
    if (!realpath(info.dli_fname, real)) return 0;
    char *slash = strrchr(real, '/');
    if (!slash) return 0;
    *slash = '\0';
    return snprintf(out, size, "%s", real) < (int)size;
}

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_directory(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* "3.11.7 (main, ...)" -> minor version 11, or -1. */
static int python_minor(void *lib) {
    StringFunction version = (StringFunction)dlsym(lib, "Py_GetVersion");
    int major = 0, minor = -1;
    if (!version || sscanf(version(), "%d.%d", &major, &minor) != 2 || major != 3) return -1;
    return minor;
}

/* The prefix whose lib/python3.<minor>/ holds the standard library of the libpython that
 * defines `symbol`: the nearest directory above the library's real location with
 * lib/python3.<minor>/os.py and encodings/. */
static int python_home(void *symbol, int minor, char *home, size_t size) {
    Dl_info info;
    char dir[PATH_MAX], probe[PATH_MAX + 64];
    if (!dladdr(symbol, &info) || !info.dli_fname || !realpath(info.dli_fname, dir)) return 0;
    char *slash;
    while ((slash = strrchr(dir, '/')) != NULL) {
        *slash = '\0';
        const char *base = *dir ? dir : "";
        snprintf(probe, sizeof probe, "%s/lib/python3.%d/os.py", base, minor);
        if (is_file(probe)) {
            snprintf(probe, sizeof probe, "%s/lib/python3.%d/encodings/__init__.py", base, minor);
            if (is_file(probe)) return snprintf(home, size, "%s", *dir ? dir : "/") < (int)size;
        }
    }
    return 0;
}

/* Initialize the interpreter of `lib` with the standard library that belongs to it,
 * ignoring PYTHON* variables and site-packages (the FMU needs only the standard library and
 * its resources/); release the GIL for pythonfmu (which takes it per call). */
static int initialize_python(void *lib, void *is_initialized, int minor, char *why, size_t size) {
    char home[PATH_MAX];
    if (!python_home(is_initialized, minor, home, sizeof home)) {
        snprintf(why, size, "found no standard library (lib/python3.%d/os.py) above the library",
                 minor);
        return 0;
    }
    int *flag;
    wchar_t *(*decode)(const char *, size_t *) = (wchar_t * (*)(const char *, size_t *))
        dlsym(lib, "Py_DecodeLocale");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(lib, "Py_SetPythonHome");
    void (*initialize)(int) = (void (*)(int))dlsym(lib, "Py_InitializeEx");
    void *(*save_thread)(void) = (void *(*)(void))dlsym(lib, "PyEval_SaveThread");
    if (!initialize || !save_thread || !decode) {
        snprintf(why, size, "the library lacks Py_InitializeEx, PyEval_SaveThread or "
                            "Py_DecodeLocale");
        return 0;
    }
    static wchar_t *home_w; /* Py_SetPythonHome keeps the pointer */
    home_w = decode(home, NULL);
    if (set_home && home_w) { /* Python 3.9-3.12 */
        if ((flag = (int *)dlsym(lib, "Py_IgnoreEnvironmentFlag"))) *flag = 1;
        set_home(home_w);
    } else { /* later versions: PYTHONHOME for the time of the initialization */
        char *old = getenv("PYTHONHOME");
        char *saved = old ? strdup(old) : NULL;
        setenv("PYTHONHOME", home, 1);
        if ((flag = (int *)dlsym(lib, "Py_NoSiteFlag"))) *flag = 1;
        initialize(0);
        if (saved) {
            setenv("PYTHONHOME", saved, 1);
            free(saved);
        } else {
            unsetenv("PYTHONHOME");
        }
        goto initialized;
    }
    if ((flag = (int *)dlsym(lib, "Py_NoSiteFlag"))) *flag = 1;
    if ((flag = (int *)dlsym(lib, "Py_NoUserSiteDirectory"))) *flag = 1;
    if ((flag = (int *)dlsym(lib, "Py_UTF8Mode"))) *flag = 1; /* file names are UTF-8 */
    initialize(0); /* 0: no signal handlers in the host */
initialized:
    if (!((IntFunction)is_initialized)()) {
        snprintf(why, size, "Py_InitializeEx failed (home %.600s)", home);
        return 0;
    }
    save_thread();
    snprintf(python_description, sizeof python_description, "Python 3.%d, home %s", minor, home);
    return 1;
}

/* Make sure an initialized Python is in the process; `report` collects what was tried. */
static int ensure_python(char *report, size_t size) {
    void *is_initialized = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (is_initialized) {
        if (((IntFunction)is_initialized)()) {
            if (!*python_description)
                snprintf(python_description, sizeof python_description, "the host's Python");
            return 1;
        }
        int minor = python_minor(RTLD_DEFAULT);
        char why[512] = "";
        if (minor >= PV_MIN_MINOR && initialize_python(RTLD_DEFAULT, is_initialized, minor, why,
                                                       sizeof why))
            return 1;
        snprintf(report, size, "the process has an uninitialized libpython (3.%d) that could "
                               "not be started: %s", minor, why);
        return 0;
    }
    const char *candidates[PV_MAX_MINOR + 4];
    char sonames[PV_MAX_MINOR + 2][32];
    size_t n = 0;
    const char *override = getenv(PV_LIBPYTHON_ENV);
    if (override && *override) {
        candidates[n++] = override;
    } else {
        if (*PV_BUILD_LIBPYTHON) candidates[n++] = PV_BUILD_LIBPYTHON;
        int build_minor = -1;
        sscanf(strrchr(PV_BUILD_LIBPYTHON, '/') ? strrchr(PV_BUILD_LIBPYTHON, '/') : "",
               "/libpython3.%d", &build_minor);
        int k = 0;
        if (build_minor >= PV_MIN_MINOR) {
            snprintf(sonames[k], sizeof sonames[k], "libpython3.%d.so.1.0", build_minor);
            candidates[n++] = sonames[k++];
        }
        for (int minor = PV_MAX_MINOR; minor >= PV_MIN_MINOR; minor--) {
            if (minor == build_minor) continue;
            snprintf(sonames[k], sizeof sonames[k], "libpython3.%d.so.1.0", minor);
            candidates[n++] = sonames[k++];
        }
    }
    size_t used = (size_t)snprintf(report, size, "found no usable shared libpython 3.%d or "
                                   "newer (install one, e.g. Debian's libpython3.11, or set %s "
                                   "to the path of a libpython3.X.so.1.0); tried:",
                                   PV_MIN_MINOR, PV_LIBPYTHON_ENV);
    for (size_t i = 0; i < n; i++) {
        char why[768] = "";
        void *lib = dlopen(candidates[i], RTLD_NOW | RTLD_GLOBAL);
        if (!lib) {
            snprintf(why, sizeof why, "%s", dlerror());
        } else {
            int minor = python_minor(lib);
            void *sym = dlsym(lib, "Py_IsInitialized");
            if (minor < PV_MIN_MINOR || !sym) {
                snprintf(why, sizeof why, "not a libpython 3.%d or newer", PV_MIN_MINOR);
            } else if (initialize_python(lib, sym, minor, why, sizeof why)) {
                size_t len = strlen(python_description);
                snprintf(python_description + len, sizeof python_description - len,
                         ", library %s", candidates[i]);
                return 1;
            }
        }
        if (used < size)
            used += (size_t)snprintf(report + used, size - used, " %s (%s);", candidates[i], why);
    }
    return 0;
}

static void free_pool(void);

static void release_at_unload(void) {
    /* Runs at this library's dlclose, or at exit (atexit from a shared object), before the
     * static destructors of pythonfmu's binary, which was loaded after it was registered.
     * That binary resets its static PyState in finalizePythonInterpreter, a destructor that
     * runs after the static itself has been destroyed (a use after free that can abort the
     * process at exit). Resetting it here first, while it is alive, leaves nothing for the
     * two to free twice; then the binary can be unloaded (else every extraction of the FMU
     * that a host loads would stay mapped). */
    free_pool();
    if (!inner_handle) return;
    void (*finalize)(void) = (void (*)(void))dlsym(inner_handle, "finalizePythonInterpreter");
    if (finalize) finalize();
    dlclose(inner_handle);
    inner_handle = NULL;
}

#define LOAD(field, name) \
    if (!(inner.field = (name##TYPE *)dlsym(handle, #name))) missing = #name

/* Load everything once (retried after a failure); 1 on success, else `report` says why. */
static int load(char *report, size_t size) {
    pthread_mutex_lock(&load_lock);
    int ok = inner_handle != NULL;
    if (!ok && ensure_python(report, size)) {
        char path[PATH_MAX];
        if (!own_directory(path, sizeof path)) {
            snprintf(report, size, "cannot locate this library's own folder");
        } else {
            size_t len = strlen(path);
            snprintf(path + len, sizeof path - len, "/%s", PV_INNER_LIBRARY);
            void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
            if (!handle) {
                snprintf(report, size, "cannot load pythonfmu's binary %s: %s", path, dlerror());
            } else {
                const char *missing = NULL;
                LOAD(instantiate, fmi2Instantiate); LOAD(freeInstance, fmi2FreeInstance);
                LOAD(setupExperiment, fmi2SetupExperiment);
                LOAD(enterInitializationMode, fmi2EnterInitializationMode);
                LOAD(exitInitializationMode, fmi2ExitInitializationMode);
                LOAD(terminate, fmi2Terminate); LOAD(reset, fmi2Reset);
                LOAD(getReal, fmi2GetReal); LOAD(getInteger, fmi2GetInteger);
                LOAD(getBoolean, fmi2GetBoolean); LOAD(getString, fmi2GetString);
                LOAD(setReal, fmi2SetReal); LOAD(setInteger, fmi2SetInteger);
                LOAD(setBoolean, fmi2SetBoolean); LOAD(setString, fmi2SetString);
                LOAD(getFMUstate, fmi2GetFMUstate); LOAD(setFMUstate, fmi2SetFMUstate);
                LOAD(freeFMUstate, fmi2FreeFMUstate);
                LOAD(serializedFMUstateSize, fmi2SerializedFMUstateSize);
                LOAD(serializeFMUstate, fmi2SerializeFMUstate);
                LOAD(deSerializeFMUstate, fmi2DeSerializeFMUstate); LOAD(doStep, fmi2DoStep);
                if (missing) {
                    snprintf(report, size, "pythonfmu's binary %s lacks %s", path, missing);
                } else {
                    inner_handle = handle;
                    atexit(release_at_unload);
                    ok = 1;
                }
            }
        }
    }
    pthread_mutex_unlock(&load_lock);
    return ok;
}

/* ---------------------------------------------------------------------------------------
 * Instances and the state machine
 * ------------------------------------------------------------------------------------- */

typedef enum {
    INSTANTIATED = 1, INITIALIZATION = 2, STEP_COMPLETE = 4, STEP_FAILED = 8,
    TERMINATED = 16, ERROR = 32, FATAL = 64
} State;

static const char *state_name(State s) {
    switch (s) {
    case INSTANTIATED: return "instantiated";
    case INITIALIZATION: return "initialization mode";
    case STEP_COMPLETE: return "step complete";
    case STEP_FAILED: return "step failed";
    case TERMINATED: return "terminated";
    case ERROR: return "error";
    default: return "fatal";
    }
}

#define PV_MAGIC 0x56414c56u       /* "VALV" */
#define PV_STATE_MAGIC 0x53544154u /* "STAT" */

struct Front;

/* One instance of pythonfmu's binary, with the callbacks it was given (it keeps a pointer to
 * them). fmi2FreeInstance returns it to a pool, and fmi2Instantiate takes one from there
 * with fmi2Reset (a fresh Python slave with the defaults): pythonfmu's fmi2Instantiate leaks
 * about 1 kB of Python objects each time (findClass), its fmi2Reset does not. */
typedef struct Slot {
    fmi2Component inner;
    fmi2CallbackFunctions to_inner; /* ours: logger forward_log, environment this slot */
    struct Front *owner;            /* NULL while pooled */
    char *resources;
    struct Slot *next;              /* in the pool */
} Slot;

#define POOL_MAX 8
static Slot *pool; /* idle slots, guarded by load_lock */
static int pooled;

typedef struct Front {
    unsigned magic;
    State state;
    int experiment_set;
    Slot *slot;
    fmi2Component inner;            /* slot->inner */
    fmi2CallbackFunctions host;     /* the host's callbacks */
    char *name;
    int logging_on;                 /* loggingOn of fmi2Instantiate, for fmi2Reset */
    unsigned categories;            /* enabled categories */
    fmi2Status logged;              /* worst status logged during the current call */
    double start_time, last_successful_time;
    int rest_announced;             /* the slave logged PV_REST_CATEGORY in this call */
    int resting;                    /* the front completes steps itself ... */
    double rest_from;               /* ... and the slave's own time is still this */
    double rest_last_point, rest_last_step; /* the last step it completed */
    double *known;                  /* last Real value accepted per value reference */
    unsigned char *is_known;
    size_t n_known;
} Front;

typedef struct {
    unsigned magic;
    State state;
    fmi2FMUstate inner;
} FrontState;

static void forward_log(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Front *f = ((Slot *)env)->owner;
    (void)instance;
    if (!f) return;
    if (category && strcmp(category, PV_REST_CATEGORY) == 0) {
        f->rest_announced = 1;
        return;
    }
    if (status > f->logged && status <= fmi2Fatal) f->logged = status;
    unsigned bit = category_bit(category, status);
    if (f->categories & bit) host_log(&f->host, f->name, status, bit, message ? message : "");
}

static void front_log(Front *f, fmi2Status status, const char *format, ...) {
    char text[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    if (status > f->logged && status <= fmi2Fatal) f->logged = status;
    unsigned bit = category_bit(NULL, status);
    if (f->categories & bit) host_log(&f->host, f->name, status, bit, text);
}

/* The call's status: the worse of pythonfmu's and the worst logged; errors change state. */
static fmi2Status finish(Front *f, fmi2Status status) {
    if (status < f->logged) status = f->logged;
    if (status == fmi2Fatal) f->state = FATAL;
    else if (status == fmi2Error) f->state = ERROR;
    return status;
}

static Front *checked(fmi2Component c) {
    Front *f = (Front *)c;
    return (f && f->magic == PV_MAGIC) ? f : NULL;
}

/* --- rest: steps the front completes itself ------------------------------------------- */

/* Hand the time the front stepped alone to the slave. Its state does not move, only its
 * time, so two steps do: up to the last step the front completed, then that step itself,
 * whose end the slave computes as the front did (the host's point + step): its clock lands
 * on the host's time exactly, as if every step had reached it. */
static fmi2Status catch_up(Front *f) {
    if (!f->resting) return fmi2OK;
    f->resting = 0;
    if (!(f->last_successful_time > f->rest_from)) return fmi2OK;
    fmi2Status status = fmi2OK;
    if (f->rest_last_point > f->rest_from)
        status = inner.doStep(f->inner, f->rest_from, f->rest_last_point - f->rest_from,
                              fmi2False);
    if (status > fmi2Warning) return status;
    fmi2Status last = inner.doStep(f->inner, f->rest_last_point, f->rest_last_step, fmi2False);
    return last > status ? last : status;
}

static void forget_values(Front *f) {
    if (f->is_known) memset(f->is_known, 0, f->n_known);
}

/* 1 if every value equals the one last accepted for its value reference. */
static int all_known(const Front *f, const fmi2ValueReference vr[], size_t nvr,
                     const fmi2Real value[]) {
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= f->n_known || !f->is_known[vr[i]] || f->known[vr[i]] != value[i]) return 0;
    return 1;
}

static void remember_values(Front *f, const fmi2ValueReference vr[], size_t nvr,
                            const fmi2Real value[], int accepted) {
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= PV_KNOWN_MAX) continue;
        if (vr[i] >= f->n_known) {
            size_t n = (size_t)vr[i] + 16 < PV_KNOWN_MAX ? (size_t)vr[i] + 16 : PV_KNOWN_MAX;
            double *known = realloc(f->known, n * sizeof *known);
            if (known) f->known = known;
            unsigned char *is_known = realloc(f->is_known, n);
            if (!known || !is_known) { /* out of memory: keep nothing */
                if (is_known) f->is_known = is_known;
                forget_values(f);
                return;
            }
            memset(is_known + f->n_known, 0, n - f->n_known);
            f->is_known = is_known;
            f->n_known = n;
        }
        f->known[vr[i]] = value[i];
        f->is_known[vr[i]] = (unsigned char)accepted;
    }
}

/* Begin a call allowed in `allowed`; returns from the caller with fmi2Error otherwise. */
#define BEGIN(function, allowed)                                                            \
    Front *f = checked(c);                                                                  \
    if (!f) return fmi2Error;                                                               \
    f->logged = fmi2OK;                                                                     \
    if (f->state == FATAL) return fmi2Fatal;                                                \
    if (!(f->state & (allowed))) {                                                          \
        front_log(f, fmi2Error, "%s is not allowed in the state '%s' (FMI 2.0 section "    \
                  "4.2.4)%s", function, state_name(f->state),                               \
                  f->state == ERROR ? ": after fmi2Error only fmi2SetFMUstate, fmi2Reset "  \
                  "and fmi2FreeInstance lead on" : "");                                      \
        return finish(f, fmi2Error);                                                        \
    }

#define REQUIRE(condition, ...)                                                             \
    if (!(condition)) {                                                                     \
        front_log(f, fmi2Error, __VA_ARGS__);                                               \
        return finish(f, fmi2Error);                                                        \
    }

#define ANY_LIVE (INSTANTIATED | INITIALIZATION | STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR)
#define READABLE (INITIALIZATION | STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR)
#define SETTABLE (INSTANTIATED | INITIALIZATION | STEP_COMPLETE)

/* ---------------------------------------------------------------------------------------
 * Resource URIs: file:///path, file:/path, file://localhost/path, percent-encoded
 * ------------------------------------------------------------------------------------- */

static int hex_value(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    ch = (char)tolower((unsigned char)ch);
    return (ch >= 'a' && ch <= 'f') ? ch - 'a' + 10 : -1;
}

/* The local path of a file URI, or NULL with `why` set. */
static char *uri_to_path(const char *uri, char *why, size_t size) {
    if (!uri) {
        snprintf(why, size, "no resource location (NULL)");
        return NULL;
    }
    if (strncasecmp(uri, "file:", 5) != 0) {
        snprintf(why, size, "the resource location \"%s\" is not a file URI (file:///path, "
                            "file:/path or file://localhost/path)", uri);
        return NULL;
    }
    const char *rest = uri + 5;
    if (strncmp(rest, "//", 2) == 0) {
        rest += 2;
        if (strncasecmp(rest, "localhost/", 10) == 0) rest += 9;
        else if (*rest != '/') {
            snprintf(why, size, "the resource location \"%s\" names another host; only local "
                                "files can be loaded", uri);
            return NULL;
        }
    }
    if (*rest != '/') {
        snprintf(why, size, "the resource location \"%s\" is not an absolute file URI", uri);
        return NULL;
    }
    char *path = malloc(strlen(rest) + 1), *out = path;
    if (!path) {
        snprintf(why, size, "out of memory");
        return NULL;
    }
    for (const char *p = rest; *p; p++) {
        if (*p == '?' || *p == '#') break; /* no query or fragment in a folder's URI */
        if (*p != '%') {
            *out++ = *p;
            continue;
        }
        int hi = hex_value(p[1]), lo = hi < 0 ? -1 : hex_value(p[2]);
        if (hi < 0 || lo < 0 || (hi == 0 && lo == 0)) {
            snprintf(why, size, "the resource location \"%s\" has an invalid percent-encoding",
                     uri);
            free(path);
            return NULL;
        }
        *out++ = (char)(hi * 16 + lo);
        p += 2;
    }
    *out = '\0';
    return path;
}

/* A pooled slot for `resources`, or NULL. */
static Slot *take_slot(const char *resources) {
    pthread_mutex_lock(&load_lock);
    Slot **link = &pool;
    while (*link && strcmp((*link)->resources, resources) != 0) link = &(*link)->next;
    Slot *slot = *link;
    if (slot) {
        *link = slot->next;
        slot->next = NULL;
        pooled--;
    }
    pthread_mutex_unlock(&load_lock);
    return slot;
}

static void free_slot(Slot *slot) {
    inner.freeInstance(slot->inner);
    free(slot->resources);
    free(slot);
}

static void give_slot(Slot *slot) {
    slot->owner = NULL;
    pthread_mutex_lock(&load_lock);
    int keep = pooled < POOL_MAX;
    if (keep) {
        slot->next = pool;
        pool = slot;
        pooled++;
    }
    pthread_mutex_unlock(&load_lock);
    if (!keep) free_slot(slot);
}

/* At unload: free the idle slots while Python runs (a Python host has finalized its
 * interpreter before the C library's exit handlers; then the slots are left alone). */
static void free_pool(void) {
    IntFunction is_initialized = (IntFunction)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    pthread_mutex_lock(&load_lock);
    Slot *slot = pool;
    pool = NULL;
    pooled = 0;
    pthread_mutex_unlock(&load_lock);
    while (slot) {
        Slot *next = slot->next;
        if (is_initialized && is_initialized()) free_slot(slot);
        slot = next;
    }
}

/* ---------------------------------------------------------------------------------------
 * FMI 2.0 functions
 * ------------------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "";
    char why[8192];
    if (fmuType != fmi2CoSimulation) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: this FMU supports "
                  "co-simulation only (fmuType = %d, expected fmi2CoSimulation = %d)",
                  (int)fmuType, (int)fmi2CoSimulation);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, PV_GUID) != 0) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: GUID \"%s\" does not match "
                  "this FMU's \"%s\" (is the modelDescription.xml from another FMU?)",
                  fmuGUID ? fmuGUID : "(NULL)", PV_GUID);
        return NULL;
    }
    char *resources = uri_to_path(fmuResourceLocation, why, sizeof why);
    if (!resources) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: %s", why);
        return NULL;
    }
    char probe[PATH_MAX + 32];
    snprintf(probe, sizeof probe, "%s/slavemodule.txt", resources);
    if (!is_directory(resources) || !is_file(probe) || strstr(resources, "%20")) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: the resource location \"%s\" "
                  "is not this FMU's resources folder (%s)", fmuResourceLocation,
                  !is_directory(resources) ? "no such folder"
                  : !is_file(probe)        ? "it has no slavemodule.txt"
                                           : "pythonfmu cannot load a path containing \"%20\"");
        free(resources);
        return NULL;
    }
    if (!load(why, sizeof why)) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: cannot start the Python model: "
                  "%s", why);
        free(resources);
        return NULL;
    }
    Front *f = calloc(1, sizeof *f);
    if (!f || !(f->name = strdup(name))) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: out of memory");
        free(f);
        free(resources);
        return NULL;
    }
    f->magic = PV_MAGIC;
    if (functions) f->host = *functions;
    f->logging_on = loggingOn;
    f->categories = loggingOn ? CAT_ALL : CAT_ALWAYS;
    Slot *slot = take_slot(resources);
    if (slot) { /* a pooled instance: fmi2Reset gives a fresh slave with the defaults */
        slot->owner = f;
        if (inner.reset(slot->inner) > fmi2Warning) {
            slot->owner = NULL; /* broken: leak it rather than touch it again */
            slot = NULL;
            f->logged = fmi2OK;
        }
    }
    if (!slot && (slot = calloc(1, sizeof *slot)) && (slot->resources = strdup(resources))) {
        slot->to_inner.logger = forward_log;
        slot->to_inner.componentEnvironment = slot;
        slot->owner = f;
        slot->inner = inner.instantiate(name, fmuType, fmuGUID, resources, &slot->to_inner,
                                        visible, fmi2True);
    }
    free(resources);
    f->slot = slot;
    f->inner = slot ? slot->inner : NULL;
    if (f->inner) { /* a call with nothing to get hands over what __init__ logged */
        fmi2ValueReference none = 0;
        fmi2Real nothing = 0.0;
        inner.getReal(f->inner, &none, 0, &nothing);
    }
    if (!f->inner || f->logged >= fmi2Error) {
        front_log(f, fmi2Error, "fmi2Instantiate: the Python model could not be instantiated "
                  "(%s)", python_description);
        if (f->inner && f->logged < fmi2Fatal) inner.freeInstance(f->inner);
        if (slot) {
            free(slot->resources);
            free(slot);
        }
        f->magic = 0;
        free(f->name);
        free(f);
        return NULL;
    }
    f->state = INSTANTIATED;
    return f;
}

void fmi2FreeInstance(fmi2Component c) {
    Front *f = checked(c);
    if (!f) return;
    if (f->state != FATAL) give_slot(f->slot); /* else it may be corrupt: leak it */
    f->magic = 0;
    free(f->known);
    free(f->is_known);
    free(f->name);
    free(f);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", ANY_LIVE)
    REQUIRE(nCategories == 0 || categories, "fmi2SetDebugLogging: categories is NULL")
    unsigned bits = 0;
    for (size_t i = 0; i < nCategories; i++) {
        unsigned bit = 0;
        for (size_t j = 0; categories[i] && j < N_CATEGORIES; j++)
            if (strcmp(categories[i], PV_CATEGORIES[j].name) == 0) bit = PV_CATEGORIES[j].bit;
        REQUIRE(bit, "fmi2SetDebugLogging: unknown log category \"%s\" (this FMU has "
                "logEvents, logStatusWarning, logStatusDiscard, logStatusError, "
                "logStatusFatal)", categories[i] ? categories[i] : "(NULL)")
        bits |= bit;
    }
    if (nCategories == 0) bits = CAT_ALL;
    if (loggingOn) f->categories |= bits;
    else f->categories &= ~bits;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    BEGIN("fmi2SetupExperiment", INSTANTIATED)
    REQUIRE(isfinite(startTime), "fmi2SetupExperiment: startTime = %g s is not finite",
            startTime)
    REQUIRE(!stopTimeDefined || stopTime >= startTime, "fmi2SetupExperiment: stopTime = %g s "
            "is before startTime = %g s", stopTime, startTime)
    fmi2Status s = inner.setupExperiment(f->inner, toleranceDefined, tolerance, startTime,
                                         stopTimeDefined, stopTime);
    f->experiment_set = 1;
    f->start_time = f->last_successful_time = startTime;
    return finish(f, s);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN("fmi2EnterInitializationMode", INSTANTIATED)
    REQUIRE(f->experiment_set, "fmi2EnterInitializationMode: call fmi2SetupExperiment first "
            "(FMI 2.0 section 2.1.6)")
    fmi2Status s = finish(f, inner.enterInitializationMode(f->inner));
    if (s <= fmi2Warning) f->state = INITIALIZATION;
    return s;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN("fmi2ExitInitializationMode", INITIALIZATION)
    fmi2Status s = finish(f, inner.exitInitializationMode(f->inner));
    if (s <= fmi2Warning) f->state = STEP_COMPLETE;
    return s;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN("fmi2Terminate", STEP_COMPLETE | STEP_FAILED)
    fmi2Status s = finish(f, catch_up(f));
    if (s > fmi2Warning) return s;
    s = finish(f, inner.terminate(f->inner));
    if (s <= fmi2Warning) f->state = TERMINATED;
    return s;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", ANY_LIVE)
    f->resting = 0;
    forget_values(f);
    fmi2Status s = finish(f, inner.reset(f->inner));
    if (s <= fmi2Warning) {
        f->state = INSTANTIATED;
        f->experiment_set = 0;
        f->categories = f->logging_on ? CAT_ALL : CAT_ALWAYS;
        f->start_time = f->last_successful_time = 0.0;
    }
    return s;
}

#define VALUES(function, allowed, call)                                                     \
    BEGIN(function, allowed)                                                                \
    if (nvr == 0) return fmi2OK;                                                            \
    REQUIRE(vr && value, "%s: vr or value is NULL (nvr = %zu)", function, nvr)             \
    return finish(f, call);

/* For a setter: the slave catches up with the time first; the setter runs if that worked. */
#define catch_up_then(call) (finish(f, catch_up(f)) > fmi2Warning ? fmi2Error : (call))

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    VALUES("fmi2GetReal", READABLE, inner.getReal(f->inner, vr, nvr, value))
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    VALUES("fmi2GetInteger", READABLE, inner.getInteger(f->inner, vr, nvr, value))
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    VALUES("fmi2GetBoolean", READABLE, inner.getBoolean(f->inner, vr, nvr, value))
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    VALUES("fmi2GetString", READABLE, inner.getString(f->inner, vr, nvr, value))
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    BEGIN("fmi2SetReal", SETTABLE)
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr && value, "fmi2SetReal: vr or value is NULL (nvr = %zu)", nvr)
    if (all_known(f, vr, nvr, value)) return fmi2OK; /* the values it has: nothing changes */
    fmi2Status s = finish(f, catch_up(f));
    if (s > fmi2Warning) return s;
    s = finish(f, inner.setReal(f->inner, vr, nvr, value));
    remember_values(f, vr, nvr, value, s == fmi2OK);
    return s;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    VALUES("fmi2SetInteger", SETTABLE, catch_up_then(inner.setInteger(f->inner, vr, nvr, value)))
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    VALUES("fmi2SetBoolean", SETTABLE, catch_up_then(inner.setBoolean(f->inner, vr, nvr, value)))
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    BEGIN("fmi2SetString", SETTABLE)
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr && value, "fmi2SetString: vr or value is NULL (nvr = %zu)", nvr)
    for (size_t i = 0; i < nvr; i++)
        REQUIRE(value[i], "fmi2SetString: value[%zu] is NULL", i)
    fmi2Status s = finish(f, catch_up(f));
    if (s > fmi2Warning) return s;
    return finish(f, inner.setString(f->inner, vr, nvr, value));
}

/* --- FMU states ------------------------------------------------------------------------ */

static FrontState *checked_state(fmi2FMUstate state) {
    FrontState *s = (FrontState *)state;
    return (s && s->magic == PV_STATE_MAGIC) ? s : NULL;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN("fmi2GetFMUstate", ANY_LIVE)
    REQUIRE(state, "fmi2GetFMUstate: state is NULL")
    FrontState *s = checked_state(*state);
    if (*state && !s) {
        front_log(f, fmi2Error, "fmi2GetFMUstate: *state is not a state of this FMU");
        return finish(f, fmi2Error);
    }
    fmi2Status status = finish(f, catch_up(f));
    if (status > fmi2Warning) return status;
    fmi2FMUstate taken = NULL;
    status = finish(f, inner.getFMUstate(f->inner, &taken));
    if (status > fmi2Warning) return status;
    if (!s && !(s = calloc(1, sizeof *s))) {
        inner.freeFMUstate(f->inner, &taken);
        front_log(f, fmi2Error, "fmi2GetFMUstate: out of memory");
        return finish(f, fmi2Error);
    }
    if (s->inner) inner.freeFMUstate(f->inner, &s->inner); /* overwritten: FMI 2.0 2.1.8 */
    s->magic = PV_STATE_MAGIC;
    s->state = f->state;
    s->inner = taken;
    *state = s;
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    BEGIN("fmi2SetFMUstate", ANY_LIVE)
    FrontState *s = checked_state(state);
    REQUIRE(s, "fmi2SetFMUstate: not a state of this FMU")
    f->resting = 0; /* the restored state replaces the slave's time and values */
    forget_values(f);
    fmi2Status status = finish(f, inner.setFMUstate(f->inner, s->inner));
    if (status <= fmi2Warning) f->state = s->state;
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN("fmi2FreeFMUstate", ANY_LIVE)
    if (!state || !*state) return fmi2OK;
    FrontState *s = checked_state(*state);
    REQUIRE(s, "fmi2FreeFMUstate: not a state of this FMU")
    fmi2Status status = finish(f, inner.freeFMUstate(f->inner, &s->inner));
    s->magic = 0;
    free(s);
    *state = NULL;
    return status;
}

/* Serialized: a header (magic, version, FMI state, GUID), then pythonfmu's bytes. */
#define HEADER_TEXT "poppet-valve FMU state 1\n"
#define HEADER_SIZE (sizeof HEADER_TEXT - 1 + 4 + 64)

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", ANY_LIVE)
    FrontState *s = checked_state(state);
    REQUIRE(s && size, "fmi2SerializedFMUstateSize: not a state of this FMU, or size is NULL")
    size_t n = 0;
    fmi2Status status = finish(f, inner.serializedFMUstateSize(f->inner, s->inner, &n));
    *size = n + HEADER_SIZE;
    return status;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate", ANY_LIVE)
    FrontState *s = checked_state(state);
    REQUIRE(s && bytes, "fmi2SerializeFMUstate: not a state of this FMU, or bytes is NULL")
    size_t n = 0;
    fmi2Status status = finish(f, inner.serializedFMUstateSize(f->inner, s->inner, &n));
    if (status > fmi2Warning) return status;
    REQUIRE(size == n + HEADER_SIZE, "fmi2SerializeFMUstate: size = %zu, expected %zu "
            "(fmi2SerializedFMUstateSize)", size, n + HEADER_SIZE)
    memset(bytes, 0, HEADER_SIZE);
    memcpy(bytes, HEADER_TEXT, sizeof HEADER_TEXT - 1);
    unsigned char *mode = (unsigned char *)bytes + sizeof HEADER_TEXT - 1;
    mode[0] = (unsigned char)s->state;
    strncpy((char *)mode + 4, PV_GUID, 63);
    return finish(f, inner.serializeFMUstate(f->inner, s->inner, bytes + HEADER_SIZE, n));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *state) {
    BEGIN("fmi2DeSerializeFMUstate", ANY_LIVE)
    REQUIRE(serializedState && state, "fmi2DeSerializeFMUstate: serializedState or state is "
            "NULL")
    REQUIRE(size > HEADER_SIZE && memcmp(serializedState, HEADER_TEXT,
                                         sizeof HEADER_TEXT - 1) == 0,
            "fmi2DeSerializeFMUstate: the %zu bytes are not a serialized state of this FMU",
            size)
    const unsigned char *mode = (const unsigned char *)serializedState + sizeof HEADER_TEXT - 1;
    char guid[64];
    memcpy(guid, mode + 4, 63);
    guid[63] = '\0';
    REQUIRE(strcmp(guid, PV_GUID) == 0, "fmi2DeSerializeFMUstate: the state belongs to the "
            "FMU with GUID \"%s\", not to this one (\"%s\")", guid, PV_GUID)
    State taken_in = (State)mode[0];
    REQUIRE(taken_in == INSTANTIATED || taken_in == INITIALIZATION ||
                taken_in == STEP_COMPLETE || taken_in == STEP_FAILED ||
                taken_in == TERMINATED || taken_in == ERROR,
            "fmi2DeSerializeFMUstate: the state names an unknown FMI state (%d)", mode[0])
    FrontState *s = checked_state(*state);
    REQUIRE(!*state || s, "fmi2DeSerializeFMUstate: *state is not a state of this FMU")
    fmi2FMUstate made = NULL;
    fmi2Status status = finish(f, inner.deSerializeFMUstate(f->inner, serializedState + HEADER_SIZE,
                                                            size - HEADER_SIZE, &made));
    if (status > fmi2Warning) return status;
    if (!s && !(s = calloc(1, sizeof *s))) {
        inner.freeFMUstate(f->inner, &made);
        front_log(f, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return finish(f, fmi2Error);
    }
    if (s->inner) inner.freeFMUstate(f->inner, &s->inner);
    s->magic = PV_STATE_MAGIC;
    s->state = taken_in;
    s->inner = made;
    *state = s;
    return status;
}

/* --- co-simulation ----------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    BEGIN("fmi2DoStep", STEP_COMPLETE)
    REQUIRE(isfinite(currentCommunicationPoint) && isfinite(communicationStepSize) &&
                communicationStepSize > 0.0,
            "fmi2DoStep: the step from t = %g s over %g s is not a finite, positive step "
            "(FMI 2.0 section 4.2.2)", currentCommunicationPoint, communicationStepSize)
    double now = f->last_successful_time;
    if (f->resting && fabs(currentCommunicationPoint - now) <=
                          PV_TIME_TOLERANCE * (fabs(now) > 1.0 ? fabs(now) : 1.0)) {
        f->rest_last_point = currentCommunicationPoint;
        f->rest_last_step = communicationStepSize;
        f->last_successful_time = currentCommunicationPoint + communicationStepSize;
        return fmi2OK; /* it rests: nothing to compute */
    }
    fmi2Status status = finish(f, catch_up(f));
    if (status > fmi2Warning) return status;
    f->rest_announced = 0;
    status = finish(f, inner.doStep(f->inner, currentCommunicationPoint, communicationStepSize,
                                    noSetFMUStatePriorToCurrentPoint));
    if (status <= fmi2Warning) {
        f->last_successful_time = currentCommunicationPoint + communicationStepSize;
        if (f->rest_announced && status == fmi2OK) {
            f->resting = 1;
            f->rest_from = f->last_successful_time;
        }
    } else if (status == fmi2Discard) { /* pythonfmu's "refused" without a message */
        f->state = STEP_FAILED;
    }
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN("fmi2CancelStep", 0)
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN("fmi2GetStatus", STEP_COMPLETE | STEP_FAILED | TERMINATED)
    (void)s;
    (void)value;
    front_log(f, fmi2Discard, "fmi2GetStatus: this FMU never returns fmi2Pending, so there is "
              "no asynchronous status to report");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN("fmi2GetRealStatus", STEP_COMPLETE | STEP_FAILED | TERMINATED)
    REQUIRE(value, "fmi2GetRealStatus: value is NULL")
    if (s == fmi2LastSuccessfulTime) {
        *value = f->last_successful_time;
        return fmi2OK;
    }
    front_log(f, fmi2Discard, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN("fmi2GetIntegerStatus", STEP_COMPLETE | STEP_FAILED | TERMINATED)
    (void)s;
    (void)value;
    front_log(f, fmi2Discard, "fmi2GetIntegerStatus: there is no integer status");
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN("fmi2GetBooleanStatus", STEP_COMPLETE | STEP_FAILED | TERMINATED)
    REQUIRE(value, "fmi2GetBooleanStatus: value is NULL")
    if (s == fmi2Terminated) {
        *value = fmi2False; /* the valve never asks to end the simulation */
        return fmi2OK;
    }
    front_log(f, fmi2Discard, "fmi2GetBooleanStatus: only fmi2Terminated is available");
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN("fmi2GetStringStatus", STEP_COMPLETE | STEP_FAILED | TERMINATED)
    (void)s;
    (void)value;
    front_log(f, fmi2Discard, "fmi2GetStringStatus: there is no string status");
    return fmi2Discard;
}

/* --- capabilities this FMU does not declare ---------------------------------------------- */

#define NOT_SUPPORTED(function, flag)                                                       \
    BEGIN(function, ANY_LIVE)                                                               \
    front_log(f, fmi2Error, "%s is not supported (%s is false in modelDescription.xml)",   \
              function, flag);                                                              \
    return finish(f, fmi2Error);

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown,
        (void)dvUnknown;
    NOT_SUPPORTED("fmi2GetDirectionalDerivative", "providesDirectionalDerivative")
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    NOT_SUPPORTED("fmi2SetRealInputDerivatives", "canInterpolateInputs")
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    NOT_SUPPORTED("fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder > 0")
}
