/*
 * Native front of the valve FMU: the library binaries/linux64/<modelIdentifier>.so.
 *
 * pythonfmu 0.7.0's binary runs the Python slave, but on its own it
 *  - needs a host that has loaded libpython (else: "undefined symbol: _Py_NoneStruct"), and
 *    then takes its standard library from whichever python3 is first on PATH;
 *  - returns fmi2OK from every call whose Python method returns, so a refused value cannot
 *    give the fmi2Error or fmi2Discard the standard asks for;
 *  - passes messages to the host's logger as format strings ('%' crashes printf loggers),
 *    and keeps one reference to every message's text for ever (clearLogBuffer takes the
 *    attributes of each LogMsg with PyObject_GetAttr and never releases them);
 *  - does not check the GUID, crashes on some resource URIs, on a resource path or instance
 *    name that is not UTF-8 (PyUnicode_FromString/Py_BuildValue("s") fail and the NULL is
 *    used) and on some call sequences; replaces "%20" in a path by a space;
 *  - turns a string value that is not UTF-8 into fmi2Fatal;
 *  - frees a static at exit and then uses it (finalizePythonInterpreter).
 * This front is the library the host loads. It loads a shared libpython when the host has
 * none (RTLD_GLOBAL, with the home that belongs to it), then pythonfmu's binary (renamed
 * PV_INNER_LIBRARY, beside this file), and forwards every FMI 2.0 co-simulation function
 * to it after the checks the standard asks for. It knows nothing of the valve:
 *
 *  - State machine: FMI 2.0 co-simulation (section 4.2.4); a call that is not allowed in the
 *    present state returns fmi2Error with a message and never reaches pythonfmu's binary.
 *  - Strings: any bytes in any string argument are safe. pythonfmu's binary only ever gets
 *    an instance name of the front's own (ASCII), and a resource path it can take (the
 *    folder itself, or /proc/self/fd/N of it when the path is not UTF-8 or holds '%' or
 *    "file:"); a string value that is not UTF-8 is refused here with fmi2Error. Messages
 *    reach the host as one line of UTF-8 (other bytes and control characters as \xNN),
 *    escaped for printf ('%' -> "%%"), cut at PV_MESSAGE_MAX bytes.
 *  - Resources: the folder must hold this build's bundle. The build writes a digest of
 *    every file in resources/ (and of the GUID) into the folder (PV_DIGEST_FILE) and into
 *    this library (PV_BUNDLE_DIGEST); fmi2Instantiate compares the two and recomputes the
 *    digest from the files (once per folder and process), and refuses what differs.
 *  - Statuses and messages: the Python slave reports a refused value or call by logging it
 *    with the status the call must return. It logs into a list of its own ("front_messages":
 *    (status, category, text) tuples), not into pythonfmu's queue; the front empties that
 *    list after every call into Python, passes on what the host's categories ask for and
 *    drops the rest without reading it. The worst status logged during a call (or returned
 *    by pythonfmu) is the call's status. fmi2Error puts the instance into the error state,
 *    from which fmi2SetFMUstate (a valid state), fmi2Reset and fmi2FreeInstance lead out.
 *    The slave module (slavemodule.txt) offers the instances pythonfmu created for the
 *    front in a dict FRONT_INSTANCES, by the instance name the front gave them; the front
 *    takes each out of it at once (fmu_src/front_channel.py is the slave's side). A slave
 *    module without it logs through pythonfmu's queue, which keeps every message.
 *  - Logging: categories (PV_CATEGORIES) filtered as fmi2Instantiate's loggingOn and
 *    fmi2SetDebugLogging ask; errors and warnings are logged unless switched off.
 *  - FMU states carry the FMI state they were taken in and the front's clock (start and last
 *    successful time); serialized, also this FMU's GUID. pythonfmu's state is the Python
 *    object the slave's _get_fmu_state/_fmu_state_from_bytes returned: a deserialized state
 *    that the slave marks {"invalid": why} is refused at fmi2DeSerializeFMUstate.
 *  - Threads: every call into Python holds one lock of the front's own (PV_PYTHON_LOCK), so
 *    that instances driven from several host threads queue for it instead of handing the
 *    interpreter's lock back and forth at every call, and a host thread that Python does
 *    not know keeps one Python thread state for its life. The second matters most: with
 *    pythonfmu's new thread state per call, threads took 3-4 times as long as the same
 *    calls from one thread; with kept states, about as long, with or without the lock
 *    (benchmarks/threads.py measures all four ways).
 *  - Rest: when the slave logs PV_REST_CATEGORY at the end of a step, it rests and stays at
 *    rest, with outputs that do not change, as long as no value is set to something new.
 *    Until then the front completes fmi2DoStep itself (no call into Python); before any
 *    call that changes or reads the slave's state it hands the elapsed time to the slave
 *    in one step. Setting a Real to the value it already has changes nothing and is not
 *    forwarded. (The contract is documented in the slave, fmu_src/poppet_valve.py.)
 *
 * Build (valve_tools.packaging.build): cc -shared -fPIC -fvisibility=hidden
 *   -I<FMI 2.0 headers> -DPV_GUID=... -DPV_BUNDLE_DIGEST=... -DPV_BUILD_LIBPYTHON=...
 *   -DPV_INNER_LIBRARY=... valve_front.c -ldl -lpthread
 */

#define _GNU_SOURCE
#include <ctype.h>
#include <dirent.h>
#include <dlfcn.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"

#ifndef PV_GUID
#error "PV_GUID (the modelDescription's guid) must be defined"
#endif
#ifndef PV_BUNDLE_DIGEST
#error "PV_BUNDLE_DIGEST (the resources' SHA-256, valve_tools.running.bundle) must be defined"
#endif
#ifndef PV_INNER_LIBRARY
#define PV_INNER_LIBRARY "pythonfmu-export.so"
#endif
#ifndef PV_BUILD_LIBPYTHON
#define PV_BUILD_LIBPYTHON ""
#endif
/* How calls into Python are serialized (benchmarks/threads.py measures the four):
 * 0: only by the interpreter's lock, taken per call (as pythonfmu's binary does alone: a
 *    host thread Python does not know gets a new Python thread state at every call);
 * 1: by a lock of the front's own, then the interpreter's, taken per call;
 * 2: as 1, and a host thread Python does not know keeps its Python thread state;
 * 3: as 2 without the front's lock. */
#ifndef PV_PYTHON_LOCK
#define PV_PYTHON_LOCK 2
#endif
#define PV_LIBPYTHON_ENV "POPPET_VALVE_LIBPYTHON"
#define PV_DIGEST_FILE "poppet-valve-bundle.sha256" /* resources/; valve_tools.running.bundle */
#define PV_FRONT_PREFIX "poppet-valve-front/" /* instance names the slave reports to us */
#define PV_REST_CATEGORY "valveFrontRest" /* private: the slave's "I rest" (never shown) */
#define PV_KNOWN_MAX 4096                 /* value references whose last value is kept */
#define PV_TIME_TOLERANCE 1e-9            /* relative, as the slave's own check */
#define PV_MESSAGE_MAX 16384              /* bytes of a message passed on; the rest is cut */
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

static unsigned status_bit(fmi2Status status) {
    switch (status) { /* unknown or no category: by status */
    case fmi2OK: return CAT_EVENTS;
    case fmi2Warning: return CAT_WARNING;
    case fmi2Discard: return CAT_DISCARD;
    case fmi2Fatal: return CAT_FATAL;
    default: return CAT_ERROR;
    }
}

static unsigned category_bit(const char *category, fmi2Status status) {
    if (category && *category)
        for (size_t i = 0; i < N_CATEGORIES; i++)
            if (strcmp(category, PV_CATEGORIES[i].name) == 0) return PV_CATEGORIES[i].bit;
    return status_bit(status);
}

static const char *category_name(unsigned bit) {
    for (size_t i = 0; i < N_CATEGORIES; i++)
        if (PV_CATEGORIES[i].bit == bit) return PV_CATEGORIES[i].name;
    return "logStatusError";
}

/* Length (1-4) of the well-formed UTF-8 sequence at `p`, or 0 (RFC 3629: no overlong forms,
 * no surrogates, nothing above U+10FFFF). Reads no further than a NUL. */
static size_t utf8_sequence(const unsigned char *p) {
    static const unsigned char payload[] = {0, 0, 0x1f, 0x0f, 0x07};
    size_t n = p[0] < 0x80 ? 1 : p[0] >= 0xc2 && p[0] <= 0xdf ? 2
             : p[0] >= 0xe0 && p[0] <= 0xef ? 3 : p[0] >= 0xf0 && p[0] <= 0xf4 ? 4 : 0;
    if (n <= 1) return n;
    uint32_t code = p[0] & payload[n];
    for (size_t i = 1; i < n; i++) {
        if ((p[i] & 0xc0) != 0x80) return 0;
        code = code << 6 | (p[i] & 0x3f);
    }
    if ((n == 3 && (code < 0x800 || (code >= 0xd800 && code <= 0xdfff))) ||
        (n == 4 && (code < 0x10000 || code > 0x10ffff)))
        return 0;
    return n;
}

/* Index of the first byte of `text` that is not well-formed UTF-8, or -1. */
static long utf8_error(const char *text) {
    for (const unsigned char *p = (const unsigned char *)text; *p;) {
        size_t n = utf8_sequence(p);
        if (!n) return (long)(p - (const unsigned char *)text);
        p += n;
    }
    return -1;
}

/* Call the host's logger with `text` as a format string that prints `text` itself, in
 * UTF-8 (other bytes, and control characters but tab, as \xNN: a message is one line that
 * cannot move a terminal's cursor), cut after PV_MESSAGE_MAX bytes. */
static void host_log(const fmi2CallbackFunctions *host, const char *instance, fmi2Status status,
                     unsigned category, const char *text) {
    if (!host || !host->logger) return;
    size_t length = strlen(text), shown = length < PV_MESSAGE_MAX ? length : PV_MESSAGE_MAX;
    char *escaped = malloc(4 * shown + 64), *q = escaped;
    if (!escaped) return;
    const unsigned char *p = (const unsigned char *)text, *end = p + shown;
    while (p < end) {
        size_t n = utf8_sequence(p);
        if (n == 1 && *p == '%') {
            *q++ = '%';
            *q++ = '%';
        } else if (n && p + n <= end && (n > 1 || *p >= 0x20 || *p == '\t') && *p != 0x7f) {
            memcpy(q, p, n);
            q += n;
        } else { /* not UTF-8, a sequence the cut divides, or a control character */
            q += sprintf(q, "\\x%02X", *p);
            n = 1;
        }
        p += n;
    }
    if (shown < length) q += sprintf(q, " [... %zu more bytes]", length - shown);
    *q = '\0';
    host->logger(host->componentEnvironment, instance ? instance : "", status,
                 category_name(category), escaped);
    free(escaped);
}

static void host_logf(const fmi2CallbackFunctions *host, const char *instance, fmi2Status status,
                      const char *format, ...) {
    char text[PV_MESSAGE_MAX + 1];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    host_log(host, instance, status, status_bit(status), text);
}

/* ---------------------------------------------------------------------------------------
 * SHA-256 (FIPS 180-4), for the digest of the resources
 * ------------------------------------------------------------------------------------- */

typedef struct {
    uint32_t h[8];
    uint64_t length; /* bytes hashed */
    unsigned char block[64];
    size_t used;
} Sha256;

static const uint32_t SHA256_K[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
    0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
    0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
    0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
    0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
    0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
    0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
    0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
    0xc67178f2};

#define ROTR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static void sha256_block(Sha256 *s, const unsigned char *b) {
    uint32_t w[64], v[8];
    for (int i = 0; i < 16; i++)
        w[i] = (uint32_t)b[4 * i] << 24 | (uint32_t)b[4 * i + 1] << 16 |
               (uint32_t)b[4 * i + 2] << 8 | b[4 * i + 3];
    for (int i = 16; i < 64; i++)
        w[i] = w[i - 16] + (ROTR(w[i - 15], 7) ^ ROTR(w[i - 15], 18) ^ (w[i - 15] >> 3)) +
               w[i - 7] + (ROTR(w[i - 2], 17) ^ ROTR(w[i - 2], 19) ^ (w[i - 2] >> 10));
    memcpy(v, s->h, sizeof v);
    for (int i = 0; i < 64; i++) {
        uint32_t t1 = v[7] + (ROTR(v[4], 6) ^ ROTR(v[4], 11) ^ ROTR(v[4], 25)) +
                      ((v[4] & v[5]) ^ (~v[4] & v[6])) + SHA256_K[i] + w[i];
        uint32_t t2 = (ROTR(v[0], 2) ^ ROTR(v[0], 13) ^ ROTR(v[0], 22)) +
                      ((v[0] & v[1]) ^ (v[0] & v[2]) ^ (v[1] & v[2]));
        memmove(v + 1, v, 7 * sizeof v[0]);
        v[4] += t1;
        v[0] = t1 + t2;
    }
    for (int i = 0; i < 8; i++) s->h[i] += v[i];
}

static void sha256_init(Sha256 *s) {
    static const uint32_t h0[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                   0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    memcpy(s->h, h0, sizeof h0);
    s->length = 0;
    s->used = 0;
}

static void sha256_update(Sha256 *s, const void *data, size_t n) {
    const unsigned char *p = data;
    s->length += n;
    while (n) {
        size_t take = 64 - s->used < n ? 64 - s->used : n;
        memcpy(s->block + s->used, p, take);
        s->used += take;
        p += take;
        n -= take;
        if (s->used == 64) {
            sha256_block(s, s->block);
            s->used = 0;
        }
    }
}

static void sha256_hex(Sha256 *s, char hex[65]) {
    uint64_t bits = s->length * 8;
    unsigned char pad = 0x80, zero = 0, length[8];
    sha256_update(s, &pad, 1);
    while (s->used != 56) sha256_update(s, &zero, 1);
    for (int i = 0; i < 8; i++) length[i] = (unsigned char)(bits >> (56 - 8 * i));
    sha256_update(s, length, 8);
    for (int i = 0; i < 8; i++) sprintf(hex + 8 * i, "%08x", s->h[i]);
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

/* ---------------------------------------------------------------------------------------
 * Python's C API, as far as the front uses it (resolved at load, no Python headers)
 * ------------------------------------------------------------------------------------- */

typedef void PyObj;
static struct {
    int (*is_initialized)(void);
    int (*gil_ensure)(void);
    void (*gil_release)(int);
    int (*gil_check)(void);
    void *(*this_thread_state)(void);
    void *(*save_thread)(void);
    void (*restore_thread)(void *);
    void (*clear_thread_state)(void *);
    void (*delete_current_thread_state)(void);
    PyObj *(*import_module)(const char *);
    PyObj *(*get_attr)(PyObj *, const char *);
    PyObj *(*dict_get_item)(PyObj *, const char *); /* borrowed */
    int (*dict_del_item)(PyObj *, const char *);
    ssize_t (*dict_size)(PyObj *);
    ssize_t (*list_size)(PyObj *);
    PyObj *(*list_get_item)(PyObj *, ssize_t); /* borrowed */
    int (*list_set_slice)(PyObj *, ssize_t, ssize_t, PyObj *);
    PyObj *(*tuple_get_item)(PyObj *, ssize_t); /* borrowed */
    long (*long_as_long)(PyObj *);
    int (*compare_ascii)(PyObj *, const char *);
    PyObj *(*encode)(PyObj *, const char *, const char *);
    char *(*bytes_as_string)(PyObj *);
    PyObj *(*err_occurred)(void);
    void (*err_clear)(void);
    void (*inc_ref)(PyObj *);
    void (*dec_ref)(PyObj *);
    PyObj *none;
} py;

#define API(field, name) \
    if (!(*(void **)&py.field = dlsym(RTLD_DEFAULT, name))) missing = name

/* 1 when every function the front calls is there, else `report` names the missing one. */
static int resolve_python_api(char *report, size_t size) {
    const char *missing = NULL;
    API(is_initialized, "Py_IsInitialized"); API(gil_ensure, "PyGILState_Ensure");
    API(gil_release, "PyGILState_Release"); API(gil_check, "PyGILState_Check");
    API(this_thread_state, "PyGILState_GetThisThreadState");
    API(save_thread, "PyEval_SaveThread"); API(restore_thread, "PyEval_RestoreThread");
    API(clear_thread_state, "PyThreadState_Clear");
    API(delete_current_thread_state, "PyThreadState_DeleteCurrent");
    API(import_module, "PyImport_ImportModule"); API(get_attr, "PyObject_GetAttrString");
    API(dict_get_item, "PyDict_GetItemString"); API(dict_del_item, "PyDict_DelItemString");
    API(dict_size, "PyDict_Size"); API(list_size, "PyList_Size");
    API(list_get_item, "PyList_GetItem"); API(list_set_slice, "PyList_SetSlice");
    API(tuple_get_item, "PyTuple_GetItem"); API(long_as_long, "PyLong_AsLong");
    API(compare_ascii, "PyUnicode_CompareWithASCIIString");
    API(encode, "PyUnicode_AsEncodedString"); API(bytes_as_string, "PyBytes_AsString");
    API(err_occurred, "PyErr_Occurred"); API(err_clear, "PyErr_Clear");
    API(inc_ref, "Py_IncRef"); API(dec_ref, "Py_DecRef"); API(none, "_Py_NoneStruct");
    if (missing) snprintf(report, size, "the Python library lacks %s", missing);
    return missing == NULL;
}

/* --- one lock of the front's own around every call into Python --------------------------
 * FMI 2.0 hosts step instances from worker threads. pythonfmu's binary takes the
 * interpreter's lock with PyGILState_Ensure at every call, which for a thread Python does
 * not know makes a new thread state each time and deletes it after, while the other
 * threads wait for the lock. Here such a thread keeps its thread state, and a thread that
 * finds Python busy waits on this lock, so that the thread in Python takes the
 * interpreter's lock uncontended. A thread that holds the interpreter's lock already (a
 * Python host calling with it, or a logger callback calling back) does not take this one:
 * waiting for it then could deadlock. */
static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_key_t kept_state_key;
static pthread_once_t kept_state_once = PTHREAD_ONCE_INIT;

typedef struct {
    int nested; /* the thread held the interpreter's lock already */
    int kept;   /* a thread state the front keeps for this thread */
    int locked; /* python_lock taken */
    int gil;    /* PyGILState_Ensure's result */
} PythonEntry;

/* At the exit of a host thread that called in: its Python thread state goes too. Not with
 * PyGILState_Release: by now the C library may have cleared Python's own thread-specific
 * value (it clears every key's value before it calls the destructors). */
static void drop_kept_state(void *state) {
    if (!state || !py.is_initialized || !py.is_initialized()) return;
    py.restore_thread(state);
    py.clear_thread_state(state);
    py.delete_current_thread_state(); /* and releases the interpreter's lock */
}

static void make_kept_state_key(void) { pthread_key_create(&kept_state_key, drop_kept_state); }

static PythonEntry enter_python(void) {
    PythonEntry entry = {0, 0, 0, 0};
    if (py.gil_check()) {
        entry.nested = 1;
        return entry;
    }
#if PV_PYTHON_LOCK == 1 || PV_PYTHON_LOCK == 2
    pthread_mutex_lock(&python_lock);
    entry.locked = 1;
#endif
#if PV_PYTHON_LOCK >= 2
    pthread_once(&kept_state_once, make_kept_state_key);
    void *kept = pthread_getspecific(kept_state_key);
    if (kept) {
        py.restore_thread(kept);
        entry.kept = 1;
        return entry;
    }
    if (!py.this_thread_state()) { /* a host thread Python does not know: keep its state */
        py.gil_ensure();
        pthread_setspecific(kept_state_key, py.this_thread_state());
        entry.kept = 1;
        return entry;
    }
#endif
    entry.gil = py.gil_ensure();
    return entry;
}

static void leave_python(PythonEntry entry) {
    if (entry.nested) return;
    if (entry.kept) py.save_thread();
    else py.gil_release(entry.gil);
    if (entry.locked) pthread_mutex_unlock(&python_lock);
}

/* Run `call` (a call into pythonfmu's binary) in Python, then hand the slave's messages on. */
#define IN_PYTHON(slot, result, call)                                                       \
    do {                                                                                    \
        PythonEntry entry_ = enter_python();                                                \
        result = (call);                                                                    \
        take_messages(slot);                                                                \
        leave_python(entry_);                                                               \
    } while (0)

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
    /* Threads that outlive this library must not run its destructor: their thread states
     * stay with Python (a few kB each), valid should they call Python again. */
    if (pthread_once(&kept_state_once, make_kept_state_key) == 0)
        pthread_key_delete(kept_state_key);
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
    if (!ok && ensure_python(report, size) && resolve_python_api(report, size)) {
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
 * them) and the Python slave it runs. fmi2FreeInstance returns it to a pool, and
 * fmi2Instantiate takes one from there with fmi2Reset (a fresh Python slave with the
 * defaults): pythonfmu's fmi2Instantiate leaks about 1 kB of Python objects each time
 * (findClass), its fmi2Reset does not. */
typedef struct Slot {
    fmi2Component inner;
    fmi2CallbackFunctions to_inner; /* ours: logger forward_log, environment this slot */
    struct Front *owner;            /* NULL while pooled */
    char *resources;                /* the folder, as the host named it */
    char module[128];               /* the slave module (slavemodule.txt) */
    char name[48];                  /* the instance name pythonfmu and the slave know */
    PyObj *instance, *messages;     /* the slave and its list of messages for the front */
    struct Slot *next;              /* in the pool */
} Slot;

#define POOL_MAX 8
static Slot *pool; /* idle slots, guarded by load_lock */
static int pooled;
static unsigned slots_made; /* guarded by load_lock */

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

/* An FMU state: the slave's (pythonfmu's) and the front's own part of the instance. */
typedef struct {
    unsigned magic;
    State state;
    int experiment_set;
    double start_time, last_successful_time;
    fmi2FMUstate inner;
} FrontState;

/* The worst status logged during the present call is the call's status. */
static void note_message(Front *f, fmi2Status status) {
    if (status > f->logged && status <= fmi2Fatal) f->logged = status;
}

/* pythonfmu's own messages (its fatal errors; the slave's go through take_messages). */
static void forward_log(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Front *f = ((Slot *)env)->owner;
    (void)instance;
    if (!f) return;
    if (category && strcmp(category, PV_REST_CATEGORY) == 0) {
        f->rest_announced = 1;
        return;
    }
    unsigned bit = category_bit(category, status);
    note_message(f, status);
    if (f->categories & bit) host_log(&f->host, f->name, status, bit, message ? message : "");
}

/* The category bit of the slave's category `category` (a str or None), or 0 for the rest
 * announcement. In Python. */
static unsigned slave_category_bit(PyObj *category, fmi2Status status) {
    if (category == py.none) return status_bit(status);
    if (py.compare_ascii(category, PV_REST_CATEGORY) == 0) return 0;
    for (size_t i = 0; i < N_CATEGORIES; i++)
        if (py.compare_ascii(category, PV_CATEGORIES[i].name) == 0) return PV_CATEGORIES[i].bit;
    if (py.err_occurred()) py.err_clear(); /* not a str */
    return status_bit(status);
}

/* Hand the messages the slave logged to its owner's host and empty the list. Messages in
 * categories that are switched off are dropped unread. In Python. */
static void take_messages(Slot *slot) {
    if (!slot || !slot->messages) return;
    ssize_t n = py.list_size(slot->messages);
    if (n <= 0) {
        if (n < 0) py.err_clear();
        return;
    }
    Front *f = slot->owner;
    for (ssize_t i = 0; f && i < n; i++) {
        PyObj *item = py.list_get_item(slot->messages, i);
        PyObj *code = item ? py.tuple_get_item(item, 0) : NULL;
        PyObj *category = code ? py.tuple_get_item(item, 1) : NULL;
        PyObj *text = category ? py.tuple_get_item(item, 2) : NULL;
        long value = text ? py.long_as_long(code) : -1;
        if (!text || value < fmi2OK || value > fmi2Fatal) {
            py.err_clear();
            continue;
        }
        fmi2Status status = (fmi2Status)value;
        unsigned bit = slave_category_bit(category, status);
        if (!bit) {
            f->rest_announced = 1;
            continue;
        }
        note_message(f, status);
        if (!(f->categories & bit)) continue; /* switched off: never read */
        PyObj *bytes = py.encode(text, "utf-8", "backslashreplace");
        const char *chars = bytes ? py.bytes_as_string(bytes) : NULL;
        if (chars) host_log(&f->host, f->name, status, bit, chars);
        else py.err_clear();
        if (bytes) py.dec_ref(bytes);
    }
    if (py.list_set_slice(slot->messages, 0, n, NULL) != 0) py.err_clear();
}

/* Find the slave pythonfmu made for `slot` (the slave module's FRONT_INSTANCES[name]) and
 * keep it and its message list: 1. A slave module without FRONT_INSTANCES offers no list:
 * its messages come through pythonfmu's queue (which keeps them), 1 too. 0 if the module
 * offers the dict but not the instance or its list. In Python. */
static int bind_slave(Slot *slot) {
    if (slot->messages) py.dec_ref(slot->messages);
    if (slot->instance) py.dec_ref(slot->instance);
    slot->instance = slot->messages = NULL;
    PyObj *module = py.import_module(slot->module);
    PyObj *registry = module ? py.get_attr(module, "FRONT_INSTANCES") : NULL;
    if (module && !registry) { /* not a slave made for the front */
        py.err_clear();
        py.dec_ref(module);
        return 1;
    }
    PyObj *instance = registry ? py.dict_get_item(registry, slot->name) : NULL;
    if (instance) {
        py.inc_ref(instance);
        if (py.dict_del_item(registry, slot->name) != 0) py.err_clear();
    }
    PyObj *messages = instance ? py.get_attr(instance, "front_messages") : NULL;
    if (registry) py.dec_ref(registry);
    if (module) py.dec_ref(module);
    if (!messages || py.list_size(messages) < 0) {
        py.err_clear();
        if (messages) py.dec_ref(messages);
        if (instance) py.dec_ref(instance);
        return 0;
    }
    slot->instance = instance;
    slot->messages = messages;
    return 1;
}

static void front_log(Front *f, fmi2Status status, const char *format, ...) {
    char text[PV_MESSAGE_MAX + 1];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    unsigned bit = status_bit(status);
    note_message(f, status);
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
    fmi2Status status = fmi2OK, last;
    PythonEntry entry = enter_python();
    if (f->rest_last_point > f->rest_from)
        status = inner.doStep(f->inner, f->rest_from, f->rest_last_point - f->rest_from,
                              fmi2False);
    last = status > fmi2Warning ? status
                                : inner.doStep(f->inner, f->rest_last_point, f->rest_last_step,
                                               fmi2False);
    take_messages(f->slot);
    leave_python(entry);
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

/* ---------------------------------------------------------------------------------------
 * Resource folders: this build's bundle, and a path pythonfmu's binary can take
 * ------------------------------------------------------------------------------------- */

/* A resources folder this process has checked, with the path pythonfmu's binary gets. */
typedef struct Folder {
    char *path;
    char alias[48]; /* "" (the path itself) or /proc/self/fd/N (the descriptor stays open) */
    struct Folder *next;
} Folder;
static Folder *folders; /* guarded by load_lock */

typedef struct {
    char **names;
    size_t n, capacity;
} Names;

static int by_name(const void *a, const void *b) {
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Collect the files under root/relative (relative "" at the top), as
 * valve_tools.running.bundle counts them: every regular file but PV_DIGEST_FILE, no
 * __pycache__ folder. */
static int collect_files(const char *root, const char *relative, Names *names, int depth) {
    char folder[PATH_MAX];
    if (snprintf(folder, sizeof folder, "%s%s%s", root, *relative ? "/" : "", relative) >=
            (int)sizeof folder || depth > 16)
        return 0;
    DIR *dir = opendir(folder);
    if (!dir) return 0;
    int ok = 1;
    struct dirent *entry;
    while (ok && (entry = readdir(dir)) != NULL) {
        const char *name = entry->d_name;
        if (!strcmp(name, ".") || !strcmp(name, "..") ||
            (!*relative && !strcmp(name, PV_DIGEST_FILE)))
            continue;
        char path[PATH_MAX], child[PATH_MAX];
        struct stat st;
        if (snprintf(path, sizeof path, "%s/%s", folder, name) >= (int)sizeof path ||
            snprintf(child, sizeof child, "%s%s%s", relative, *relative ? "/" : "", name) >=
                (int)sizeof child || stat(path, &st) != 0) {
            ok = 0;
        } else if (S_ISDIR(st.st_mode)) {
            if (strcmp(name, "__pycache__") != 0) ok = collect_files(root, child, names, depth + 1);
        } else if (S_ISREG(st.st_mode)) {
            if (names->n == names->capacity) {
                size_t capacity = names->capacity ? 2 * names->capacity : 64;
                char **grown = capacity < 65536 ? realloc(names->names, capacity * sizeof *grown)
                                                : NULL;
                if (!grown) ok = 0;
                else names->names = grown, names->capacity = capacity;
            }
            if (ok && !(names->names[names->n++] = strdup(child))) names->n--, ok = 0;
        }
    }
    closedir(dir);
    return ok;
}

/* SHA-256 of the GUID and the files of `resources` (valve_tools.running.bundle's
 * bundle_digest): guid NUL, then per file in byte order of its relative path: path NUL size
 * NUL content. */
static int resources_digest(const char *resources, char hex[65]) {
    Names names = {NULL, 0, 0};
    int ok = collect_files(resources, "", &names, 0);
    Sha256 sha;
    sha256_init(&sha);
    sha256_update(&sha, PV_GUID, sizeof PV_GUID); /* with its NUL */
    if (ok) qsort(names.names, names.n, sizeof *names.names, by_name);
    for (size_t i = 0; ok && i < names.n; i++) {
        char path[PATH_MAX], size_text[32];
        snprintf(path, sizeof path, "%s/%s", resources, names.names[i]);
        FILE *file = fopen(path, "rb");
        struct stat st;
        if (!file || fstat(fileno(file), &st) != 0) {
            ok = 0;
        } else {
            sha256_update(&sha, names.names[i], strlen(names.names[i]) + 1);
            int n = snprintf(size_text, sizeof size_text, "%lld", (long long)st.st_size);
            sha256_update(&sha, size_text, (size_t)n + 1);
            unsigned char buffer[16384];
            size_t got;
            while ((got = fread(buffer, 1, sizeof buffer, file)) > 0)
                sha256_update(&sha, buffer, got);
            ok = !ferror(file);
        }
        if (file) fclose(file);
    }
    for (size_t i = 0; i < names.n; i++) free(names.names[i]);
    free(names.names);
    if (ok) sha256_hex(&sha, hex);
    return ok;
}

/* 1 if pythonfmu's binary can be given `path` as it is: it must be UTF-8 (pythonfmu and the
 * slave pass it through PyUnicode_FromString), and pythonfmu replaces "%20" by a space and
 * removes "file://" wherever they appear. */
static int python_takes_path(const char *path) {
    return utf8_error(path) < 0 && !strchr(path, '%') && !strstr(path, "file:");
}

/* Check that `resources` holds this build's bundle and find the path pythonfmu's binary is
 * to get for it (`alias`, PATH_MAX); 0 with `why` set if it does not. Once per folder. */
static int check_folder(const char *resources, char *alias, char *why, size_t size) {
    pthread_mutex_lock(&load_lock);
    Folder *folder = folders;
    while (folder && strcmp(folder->path, resources) != 0) folder = folder->next;
    pthread_mutex_unlock(&load_lock);
    if (folder) {
        snprintf(alias, PATH_MAX, "%s", *folder->alias ? folder->alias : resources);
        return 1;
    }
    char path[PATH_MAX + 64], recorded[80] = "", computed[65];
    snprintf(path, sizeof path, "%s/%s", resources, PV_DIGEST_FILE);
    FILE *file = fopen(path, "r");
    if (file) {
        if (!fgets(recorded, sizeof recorded, file)) *recorded = '\0';
        fclose(file);
        recorded[strcspn(recorded, "\r\n")] = '\0';
    }
    if (!*recorded) {
        snprintf(why, size, "it has no %s: not the resources of this valve FMU's build",
                 PV_DIGEST_FILE);
        return 0;
    }
    if (strcmp(recorded, PV_BUNDLE_DIGEST) != 0) {
        snprintf(why, size, "they are the resources of another build (bundle digest %.16s..., "
                 "this binary's is %.16s...): use the binary of the FMU they came from",
                 recorded, PV_BUNDLE_DIGEST);
        return 0;
    }
    if (!resources_digest(resources, computed)) {
        snprintf(why, size, "its files cannot be read");
        return 0;
    }
    if (strcmp(computed, PV_BUNDLE_DIGEST) != 0) {
        snprintf(why, size, "its files are not the ones this build wrote (their digest is "
                 "%.16s..., the build's %.16s...): files were changed, added or removed "
                 "after the FMU was built; extract the FMU again", computed, PV_BUNDLE_DIGEST);
        return 0;
    }
    if (!(folder = calloc(1, sizeof *folder)) || !(folder->path = strdup(resources))) {
        free(folder);
        snprintf(why, size, "out of memory");
        return 0;
    }
    if (!python_takes_path(resources)) {
        int fd = open(resources, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
        snprintf(folder->alias, sizeof folder->alias, "/proc/self/fd/%d", fd);
        if (fd < 0 || !is_file(strcat(strcpy(path, folder->alias), "/slavemodule.txt"))) {
            snprintf(why, size, "its path cannot be given to Python as it is (it is not UTF-8, "
                     "or holds '%%' or \"file:\"), and /proc/self/fd, through which it would "
                     "be, is not available");
            if (fd >= 0) close(fd);
            free(folder->path);
            free(folder);
            return 0;
        }
    }
    snprintf(alias, PATH_MAX, "%s", *folder->alias ? folder->alias : resources);
    pthread_mutex_lock(&load_lock);
    folder->next = folders;
    folders = folder;
    pthread_mutex_unlock(&load_lock);
    return 1;
}

/* The slave module slavemodule.txt names (a Python identifier), or 0. */
static int slave_module(const char *resources, char *module, size_t size) {
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/slavemodule.txt", resources);
    FILE *file = fopen(path, "r");
    if (!file) return 0;
    int ok = fgets(module, (int)size, file) != NULL;
    fclose(file);
    if (!ok) return 0;
    module[strcspn(module, "\r\n")] = '\0';
    for (const char *p = module; *p; p++)
        if (!isalnum((unsigned char)*p) && *p != '_') return 0;
    return *module != '\0';
}

/* --- the pool of slots --------------------------------------------------------------- */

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
    PythonEntry entry = enter_python();
    if (slot->messages) py.dec_ref(slot->messages);
    if (slot->instance) py.dec_ref(slot->instance);
    inner.freeInstance(slot->inner);
    leave_python(entry);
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
    pthread_mutex_lock(&load_lock);
    Slot *slot = pool;
    pool = NULL;
    pooled = 0;
    pthread_mutex_unlock(&load_lock);
    while (slot) {
        Slot *next = slot->next;
        if (py.is_initialized && py.is_initialized()) free_slot(slot);
        slot = next;
    }
}

/* ---------------------------------------------------------------------------------------
 * FMI 2.0 functions
 * ------------------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

/* A slot running a fresh slave for `f`: from the pool (fmi2Reset), or a new instance of
 * pythonfmu's binary; NULL if neither works. */
static Slot *slot_for(Front *f, const char *resources, const char *alias, fmi2Boolean visible) {
    Slot *slot = take_slot(resources);
    if (slot) { /* a pooled instance: fmi2Reset gives a fresh slave with the defaults */
        fmi2Status s;
        slot->owner = f;
        IN_PYTHON(slot, s, inner.reset(slot->inner) > fmi2Warning ? fmi2Error
                           : bind_slave(slot)                     ? fmi2OK
                                                                  : fmi2Error);
        if (s == fmi2OK) return slot;
        slot->owner = NULL; /* broken: leak it rather than touch it again */
        f->logged = fmi2OK;
    }
    if (!(slot = calloc(1, sizeof *slot)) || !(slot->resources = strdup(resources)) ||
        !slave_module(resources, slot->module, sizeof slot->module)) {
        if (slot) free(slot->resources);
        free(slot);
        return NULL;
    }
    pthread_mutex_lock(&load_lock);
    snprintf(slot->name, sizeof slot->name, "%s%u", PV_FRONT_PREFIX, ++slots_made);
    pthread_mutex_unlock(&load_lock);
    slot->to_inner.logger = forward_log;
    slot->to_inner.componentEnvironment = slot;
    slot->owner = f;
    int bound = 0;
    PythonEntry entry = enter_python();
    slot->inner = inner.instantiate(slot->name, fmi2CoSimulation, PV_GUID, alias,
                                    &slot->to_inner, visible, fmi2True);
    if (slot->inner) bound = bind_slave(slot);
    take_messages(slot);
    leave_python(entry);
    if (!slot->inner || !bound || f->logged >= fmi2Error) {
        if (slot->inner && f->logged < fmi2Fatal) {
            slot->owner = NULL;
            free_slot(slot);
        } else { /* after pythonfmu's fmi2Fatal its instance may be corrupt: leak it */
            free(slot->resources);
            free(slot);
        }
        return NULL;
    }
    return slot;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "";
    char why[8192], alias[PATH_MAX];
    if (fmuType != fmi2CoSimulation) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: this FMU supports "
                  "co-simulation only (fmuType = %d, expected fmi2CoSimulation = %d)",
                  (int)fmuType, (int)fmi2CoSimulation);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, PV_GUID) != 0) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: GUID \"%.2000s\" does not "
                  "match this FMU's \"%s\" (is the modelDescription.xml from another FMU?)",
                  fmuGUID ? fmuGUID : "(NULL)", PV_GUID);
        return NULL;
    }
    char *resources = uri_to_path(fmuResourceLocation, why, sizeof why);
    if (!resources) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: %.4000s", why);
        return NULL;
    }
    char probe[PATH_MAX + 32];
    snprintf(probe, sizeof probe, "%s/slavemodule.txt", resources);
    int found = is_directory(resources) && is_file(probe);
    if (!found || !check_folder(resources, alias, why, sizeof why)) {
        host_logf(functions, name, fmi2Error, "fmi2Instantiate: the resource location "
                  "\"%.4000s\" is not this FMU's resources folder (%s)", fmuResourceLocation,
                  !is_directory(resources) ? "no such folder"
                  : !found                 ? "it has no slavemodule.txt"
                                           : why);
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
    f->slot = slot_for(f, resources, alias, visible);
    free(resources);
    if (!f->slot) {
        front_log(f, fmi2Error, "fmi2Instantiate: the Python model could not be instantiated "
                  "(%s)", python_description);
        f->magic = 0;
        free(f->name);
        free(f);
        return NULL;
    }
    f->inner = f->slot->inner;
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
        REQUIRE(bit, "fmi2SetDebugLogging: unknown log category \"%.200s\" (this FMU has "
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
    fmi2Status s;
    IN_PYTHON(f->slot, s, inner.setupExperiment(f->inner, toleranceDefined, tolerance,
                                                 startTime, stopTimeDefined, stopTime));
    f->experiment_set = 1;
    f->start_time = f->last_successful_time = startTime;
    return finish(f, s);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN("fmi2EnterInitializationMode", INSTANTIATED)
    REQUIRE(f->experiment_set, "fmi2EnterInitializationMode: call fmi2SetupExperiment first "
            "(FMI 2.0 section 2.1.6)")
    fmi2Status s;
    IN_PYTHON(f->slot, s, inner.enterInitializationMode(f->inner));
    s = finish(f, s);
    if (s <= fmi2Warning) f->state = INITIALIZATION;
    return s;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN("fmi2ExitInitializationMode", INITIALIZATION)
    fmi2Status s;
    IN_PYTHON(f->slot, s, inner.exitInitializationMode(f->inner));
    s = finish(f, s);
    if (s <= fmi2Warning) f->state = STEP_COMPLETE;
    return s;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN("fmi2Terminate", STEP_COMPLETE | STEP_FAILED)
    fmi2Status s = finish(f, catch_up(f));
    if (s > fmi2Warning) return s;
    IN_PYTHON(f->slot, s, inner.terminate(f->inner));
    s = finish(f, s);
    if (s <= fmi2Warning) f->state = TERMINATED;
    return s;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", ANY_LIVE)
    f->resting = 0;
    forget_values(f);
    fmi2Status s;
    int bound = 0;
    PythonEntry entry = enter_python();
    s = inner.reset(f->inner);
    if (s <= fmi2Warning) bound = bind_slave(f->slot);
    take_messages(f->slot);
    leave_python(entry);
    if (s <= fmi2Warning && !bound) {
        front_log(f, fmi2Error, "fmi2Reset: the new Python slave does not offer the front its "
                  "messages (FRONT_INSTANCES)");
        s = fmi2Error;
    }
    s = finish(f, s);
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
    fmi2Status s_;                                                                          \
    IN_PYTHON(f->slot, s_, call);                                                           \
    return finish(f, s_);

/* For a setter: the slave catches up with the time first; the setter runs if that worked. */
#define SETTER(function, call)                                                              \
    BEGIN(function, SETTABLE)                                                               \
    if (nvr == 0) return fmi2OK;                                                            \
    REQUIRE(vr && value, "%s: vr or value is NULL (nvr = %zu)", function, nvr)             \
    fmi2Status s_ = finish(f, catch_up(f));                                                 \
    if (s_ > fmi2Warning) return s_;                                                        \
    IN_PYTHON(f->slot, s_, call);                                                           \
    return finish(f, s_);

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
    IN_PYTHON(f->slot, s, inner.setReal(f->inner, vr, nvr, value));
    s = finish(f, s);
    remember_values(f, vr, nvr, value, s == fmi2OK);
    return s;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    SETTER("fmi2SetInteger", inner.setInteger(f->inner, vr, nvr, value))
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    SETTER("fmi2SetBoolean", inner.setBoolean(f->inner, vr, nvr, value))
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    BEGIN("fmi2SetString", SETTABLE)
    if (nvr == 0) return fmi2OK;
    REQUIRE(vr && value, "fmi2SetString: vr or value is NULL (nvr = %zu)", nvr)
    for (size_t i = 0; i < nvr; i++) {
        REQUIRE(value[i], "fmi2SetString: value[%zu] is NULL", i)
        long bad = utf8_error(value[i]);
        REQUIRE(bad < 0, "fmi2SetString: value[%zu] (valueReference %u) is not UTF-8 (byte "
                "%ld is 0x%02X); the value is not taken", i, vr[i], bad,
                bad < 0 ? 0 : ((const unsigned char *)value[i])[bad])
    }
    fmi2Status s = finish(f, catch_up(f));
    if (s > fmi2Warning) return s;
    IN_PYTHON(f->slot, s, inner.setString(f->inner, vr, nvr, value));
    return finish(f, s);
}

/* --- FMU states ------------------------------------------------------------------------ */

static FrontState *checked_state(fmi2FMUstate state) {
    FrontState *s = (FrontState *)state;
    return (s && s->magic == PV_STATE_MAGIC) ? s : NULL;
}

/* Free pythonfmu's state `*state` (in Python). */
static void free_inner_state(Front *f, fmi2FMUstate *state) {
    fmi2Status ignored;
    IN_PYTHON(f->slot, ignored, inner.freeFMUstate(f->inner, state));
    (void)ignored;
}

/* Put pythonfmu's state `taken` and the front's part `from` into *state (a new FrontState
 * or the one it names, whose old content is freed: FMI 2.0 section 2.1.8); 0 if out of
 * memory (then `taken` is freed). */
static int store_state(Front *f, fmi2FMUstate *state, FrontState *s, fmi2FMUstate taken,
                       const FrontState *from) {
    if (!s && !(s = calloc(1, sizeof *s))) {
        free_inner_state(f, &taken);
        return 0;
    }
    if (s->inner) free_inner_state(f, &s->inner);
    *s = *from;
    s->magic = PV_STATE_MAGIC;
    s->inner = taken;
    *state = s;
    return 1;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN("fmi2GetFMUstate", ANY_LIVE)
    REQUIRE(state, "fmi2GetFMUstate: state is NULL")
    FrontState *s = checked_state(*state);
    REQUIRE(!*state || s, "fmi2GetFMUstate: *state is not a state of this FMU")
    fmi2Status status = finish(f, catch_up(f));
    if (status > fmi2Warning) return status;
    fmi2FMUstate taken = NULL;
    IN_PYTHON(f->slot, status, inner.getFMUstate(f->inner, &taken));
    status = finish(f, status);
    if (status > fmi2Warning) return status;
    FrontState now = {PV_STATE_MAGIC, f->state, f->experiment_set, f->start_time,
                      f->last_successful_time, NULL};
    REQUIRE(store_state(f, state, s, taken, &now), "fmi2GetFMUstate: out of memory")
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    BEGIN("fmi2SetFMUstate", ANY_LIVE)
    FrontState *s = checked_state(state);
    REQUIRE(s, "fmi2SetFMUstate: not a state of this FMU")
    f->resting = 0; /* the restored state replaces the slave's time and values */
    forget_values(f);
    fmi2Status status;
    IN_PYTHON(f->slot, status, inner.setFMUstate(f->inner, s->inner));
    status = finish(f, status);
    if (status <= fmi2Warning) {
        f->state = s->state;
        f->experiment_set = s->experiment_set;
        f->start_time = s->start_time;
        f->last_successful_time = s->last_successful_time;
    }
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN("fmi2FreeFMUstate", ANY_LIVE)
    if (!state || !*state) return fmi2OK;
    FrontState *s = checked_state(*state);
    REQUIRE(s, "fmi2FreeFMUstate: not a state of this FMU")
    fmi2Status status;
    IN_PYTHON(f->slot, status, inner.freeFMUstate(f->inner, &s->inner));
    s->magic = 0;
    free(s);
    *state = NULL;
    return finish(f, status);
}

/* Serialized (valve_tools.running.bundle.STATE_HEADER_*): a header, then pythonfmu's bytes
 * (the slave's state as JSON). The header: HEADER_TEXT; 4 bytes: the FMI state it was taken
 * in, whether the experiment was set up, 0, 0; this FMU's GUID in 64 bytes (NUL-padded); the
 * start time and the last successful time as IEEE 754 doubles, little-endian. */
#define HEADER_TEXT "poppet-valve FMU state 2\n"
#define HEADER_GUID (sizeof HEADER_TEXT - 1 + 4)
#define HEADER_TIMES (HEADER_GUID + 64)
#define HEADER_SIZE (HEADER_TIMES + 16)

static void put_double(unsigned char *out, double value) {
    uint64_t bits;
    memcpy(&bits, &value, sizeof bits);
    for (int i = 0; i < 8; i++) out[i] = (unsigned char)(bits >> (8 * i));
}

static double get_double(const unsigned char *in) {
    uint64_t bits = 0;
    for (int i = 0; i < 8; i++) bits |= (uint64_t)in[i] << (8 * i);
    double value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", ANY_LIVE)
    FrontState *s = checked_state(state);
    REQUIRE(s && size, "fmi2SerializedFMUstateSize: not a state of this FMU, or size is NULL")
    size_t n = 0;
    fmi2Status status;
    IN_PYTHON(f->slot, status, inner.serializedFMUstateSize(f->inner, s->inner, &n));
    *size = n + HEADER_SIZE;
    return finish(f, status);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate", ANY_LIVE)
    FrontState *s = checked_state(state);
    REQUIRE(s && bytes, "fmi2SerializeFMUstate: not a state of this FMU, or bytes is NULL")
    size_t n = 0;
    fmi2Status status;
    IN_PYTHON(f->slot, status, inner.serializedFMUstateSize(f->inner, s->inner, &n));
    status = finish(f, status);
    if (status > fmi2Warning) return status;
    REQUIRE(size == n + HEADER_SIZE, "fmi2SerializeFMUstate: size = %zu, expected %zu "
            "(fmi2SerializedFMUstateSize)", size, n + HEADER_SIZE)
    unsigned char *head = (unsigned char *)bytes;
    memset(head, 0, HEADER_SIZE);
    memcpy(head, HEADER_TEXT, sizeof HEADER_TEXT - 1);
    head[sizeof HEADER_TEXT - 1] = (unsigned char)s->state;
    head[sizeof HEADER_TEXT] = (unsigned char)(s->experiment_set != 0);
    strncpy((char *)head + HEADER_GUID, PV_GUID, 63);
    put_double(head + HEADER_TIMES, s->start_time);
    put_double(head + HEADER_TIMES + 8, s->last_successful_time);
    IN_PYTHON(f->slot, status, inner.serializeFMUstate(f->inner, s->inner, bytes + HEADER_SIZE,
                                                        n));
    return finish(f, status);
}

/* Why the slave will not restore the state pythonfmu deserialized (the {"invalid": why}
 * that _fmu_state_from_bytes returns), malloc'd; NULL if it is a state. In Python. */
static char *state_refusal(fmi2FMUstate made) {
    PyObj *state = (PyObj *)made;
    if (!state || py.dict_size(state) < 0) {
        py.err_clear();
        return strdup("the slave did not make a state of them");
    }
    PyObj *why = py.dict_get_item(state, "invalid");
    if (!why) return NULL;
    PyObj *bytes = py.encode(why, "utf-8", "backslashreplace");
    const char *text = bytes ? py.bytes_as_string(bytes) : NULL;
    char *copy = strdup(text ? text : "the state is not usable");
    if (!text) py.err_clear();
    if (bytes) py.dec_ref(bytes);
    return copy;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *state) {
    BEGIN("fmi2DeSerializeFMUstate", ANY_LIVE)
    REQUIRE(serializedState && state, "fmi2DeSerializeFMUstate: serializedState or state is "
            "NULL")
    const unsigned char *head = (const unsigned char *)serializedState;
    REQUIRE(size > HEADER_SIZE && memcmp(head, HEADER_TEXT, sizeof HEADER_TEXT - 1) == 0,
            "fmi2DeSerializeFMUstate: the %zu bytes are not a serialized state of this FMU "
            "(they do not begin with its header, \"poppet-valve FMU state 2\")", size)
    char guid[64];
    memcpy(guid, head + HEADER_GUID, 63);
    guid[63] = '\0';
    REQUIRE(strcmp(guid, PV_GUID) == 0, "fmi2DeSerializeFMUstate: the state belongs to the "
            "FMU with GUID \"%s\", not to this one (\"%s\")", guid, PV_GUID)
    FrontState taken = {PV_STATE_MAGIC, (State)head[sizeof HEADER_TEXT - 1],
                        head[sizeof HEADER_TEXT], get_double(head + HEADER_TIMES),
                        get_double(head + HEADER_TIMES + 8), NULL};
    REQUIRE(taken.state == INSTANTIATED || taken.state == INITIALIZATION ||
                taken.state == STEP_COMPLETE || taken.state == STEP_FAILED ||
                taken.state == TERMINATED || taken.state == ERROR,
            "fmi2DeSerializeFMUstate: the state names an unknown FMI state (%d)", (int)taken.state)
    REQUIRE(head[sizeof HEADER_TEXT] <= 1 && !head[sizeof HEADER_TEXT + 1] &&
                !head[sizeof HEADER_TEXT + 2] && isfinite(taken.start_time) &&
                isfinite(taken.last_successful_time) &&
                taken.last_successful_time >= taken.start_time,
            "fmi2DeSerializeFMUstate: the header of the state is damaged (flags %d %d %d, start "
            "time %g s, last successful time %g s)", head[sizeof HEADER_TEXT],
            head[sizeof HEADER_TEXT + 1], head[sizeof HEADER_TEXT + 2], taken.start_time,
            taken.last_successful_time)
    FrontState *s = checked_state(*state);
    REQUIRE(!*state || s, "fmi2DeSerializeFMUstate: *state is not a state of this FMU")
    fmi2FMUstate made = NULL;
    fmi2Status status;
    char *refusal = NULL;
    PythonEntry entry = enter_python();
    status = inner.deSerializeFMUstate(f->inner, serializedState + HEADER_SIZE,
                                       size - HEADER_SIZE, &made);
    if (status <= fmi2Warning && (refusal = state_refusal(made)) != NULL)
        inner.freeFMUstate(f->inner, &made);
    take_messages(f->slot);
    leave_python(entry);
    status = finish(f, status);
    if (status > fmi2Warning) {
        free(refusal);
        return status;
    }
    if (refusal) {
        front_log(f, fmi2Error, "fmi2DeSerializeFMUstate: the %zu bytes are not a state of "
                  "this FMU that can be restored: %s; no state is made", size, refusal);
        free(refusal);
        return finish(f, fmi2Error);
    }
    REQUIRE(store_state(f, state, s, made, &taken), "fmi2DeSerializeFMUstate: out of memory")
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
    IN_PYTHON(f->slot, status, inner.doStep(f->inner, currentCommunicationPoint,
                                            communicationStepSize,
                                            noSetFMUStatePriorToCurrentPoint));
    status = finish(f, status);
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
