/* l1fmu's native FMI layer: the binary (binaries/linux64/<id>.so) of every l1fmu FMU.
 *
 * It exports the whole FMI 2.0 co-simulation API. The control plane (instantiate, parameters,
 * initialisation, strings, state, reset, free) is forwarded to pythonfmu's own library, shipped
 * beside this one as L1FMU_WRAPPED and opened privately (RTLD_LOCAL, by absolute path), which
 * runs the Python slave (l1fmu.fmi.adapter.ComponentSlave). The data plane runs here, without
 * the interpreter and without the GIL, for instances whose Python side registered one:
 *
 *   fmi2SetReal  copies inputs into the component's value buffer,
 *   fmi2GetReal  copies values out of it,
 *   fmi2DoStep   checks the call and calls the component's compiled kernel (a numba cfunc).
 *
 * Whatever the data plane cannot decide (a refused call, a value outside a fast table, a step
 * the kernel needs Python to prepare) is forwarded, so every refusal and its message are made
 * in one place, the Python side. Only a failing kernel is reported from here.
 *
 * Registration: before every forwarded call this layer records the instance in a thread-local
 * slot; the Python side, running inside that call, calls l1fmu_register() with the addresses
 * of its buffers (struct l1fmu_plane). Reset replaces the Python object, which registers again.
 *
 * Statuses: pythonfmu can only return OK, Discard (do_step returned False) or Fatal. The
 * Python side writes 1 into ctl[CTL_ERROR] when the call it handled failed or was refused; the
 * layer then returns fmi2Error instead. After fmi2Fatal the instance is never forwarded to again
 * (pythonfmu has freed its objects; freeing them twice crashes).
 *
 * Logging: pythonfmu hands the layer's logger its message as a printf format without
 * arguments (the Python side escapes every '%'); the layer formats it and passes the text on to
 * the host's logger as the single argument of "%s", so no text can act as a format there.
 *
 * Python: this library does not link libpython; it calls the few functions it needs through
 * pointers looked up at load time. In a Python host (fmpy, libcosimpy) the process's own
 * interpreter runs the FMU, if its minor version is the one of the export. In a native host the
 * constructor chooses an interpreter by this rule, the first that can run the FMU:
 *
 *   1. the one named by the environment variable L1FMU_PYTHON, if set (no other is tried);
 *   2. the interpreter that exported the FMU (L1FMU_PYTHON at compile time), if it still exists;
 *   3. each python3.<minor> on PATH, in PATH's order.
 *
 * "Can run it" is asked of the candidate itself: it runs resources/l1fmu_boot.py as a probe
 * (bounded by PROBE_TIMEOUT_S), which checks the version and the packages and names its
 * executable and shared libpython. The layer then opens that libpython with RTLD_GLOBAL
 * (extension modules and pythonfmu's library need the Py* symbols) and starts the interpreter
 * with the candidate as program name, so it sees that environment's site-packages, with signal
 * handlers left to the host. The choice is logged at every fmi2Instantiate with logging on; when
 * nothing can run the FMU, fmi2Instantiate logs one line saying what was tried and why each
 * failed, and returns NULL. The Python side refuses in the same way (l1fmu_refuse) when the
 * FMU's code cannot be loaded, e.g. a package is missing from the host's own interpreter.
 *
 * Exit: pythonfmu 0.7.0 releases its interpreter state twice at process exit (a static
 * destructor and a fini-array finalizer). The layer runs the wrapped library's finalizer once,
 * from an atexit handler, and closes the wrapped library in its own destructor.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"

#ifndef L1FMU_PYTHON
#error "define L1FMU_PYTHON"
#endif
#ifndef L1FMU_WRAPPED
#error "define L1FMU_WRAPPED"
#endif

#define LAYER_API __attribute__((visibility("default")))

/* ---- the shared control block and the registered data plane ----------------------------- */

/* Slots of the control block ctl[], a float64 array owned by the Python side. */
enum {
    CTL_TIME = 0,          /* the component's time (s); advanced here after a native step */
    CTL_STOP_LIMIT = 1,    /* latest allowed t + h (s) */
    CTL_FAST = 2,          /* 1 while the data plane may serve calls (initialised, not failed) */
    CTL_ERROR = 3,         /* set by Python: the call it handled returns fmi2Error */
    CTL_KERNEL_STATUS = 4, /* set here: the failure status of the kernel, 0 if none */
    CTL_SIZE = 5
};

#define STATUS_NEEDS_PREPARATION (-1)
/* l1fmu.timegrid.TIME_TOLERANCE (relative, of max(1 s, |t|)), the master's tolerance too;
   tests/test_timegrid.py keeps the two equal */
#define TIME_EPS 1e-9

typedef int32_t (*l1fmu_kernel)(double t, double h, double *values, int64_t n_values,
                                double *x, int64_t n_x, double *p, int64_t n_p);

/* What the Python side registers (mirrored by l1fmu.fmi.native.Plane). */
typedef struct {
    double *ctl;                /* CTL_SIZE slots */
    double *values;             /* every Real variable */
    int64_t n_values;
    double *x;                  /* internal state */
    int64_t n_x;
    double *p;                  /* derived parameters of the kernel */
    int64_t n_p;
    const int64_t *get_offset;  /* per value reference: offset in values, -1 if not Real */
    const int64_t *set_offset;  /* per value reference: offset if the data plane may set it */
    int64_t n_vr;
    const int64_t *inputs;      /* offsets of the Real inputs */
    int64_t n_inputs;
    const int64_t *outputs;     /* offsets of the Real outputs */
    int64_t n_outputs;
    const char *const *messages; /* messages[s]: what kernel status s means */
    int64_t n_messages;
    l1fmu_kernel kernel;        /* NULL: every call goes to the Python side */
} l1fmu_plane;

typedef struct {
    fmi2Component inner;                /* pythonfmu's instance */
    fmi2CallbackFunctions host;         /* the host's callbacks */
    fmi2CallbackFunctions mine;         /* what pythonfmu gets: our logger, this instance */
    char *name;
    int logging_on;
    int log_errors;                     /* the category of kernel failures is enabled */
    int fatal;
    char refusal[2048];                 /* why the Python side refused to instantiate */
    l1fmu_plane plane;
} Instance;

static __thread Instance *tls_current;

/* ---- pythonfmu's library ------------------------------------------------------------------ */

static struct {
    void *handle;
    char error[4352];
    void (*finalize)(void);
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
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
} wrapped;

static pthread_once_t wrapped_once = PTHREAD_ONCE_INIT;
/* Held around pythonfmu's fmi2Instantiate: it imports the FMU's Python module, and two threads
 * importing the same modules at once can make Python's import deadlock detection hand one of
 * them a partially initialised module (seen with a two-thread host: 6 of 40 processes failed
 * with "partially initialized module 'l1fmu.components.rov'"). Instantiation is rare; the
 * data plane never takes this lock. */
static pthread_mutex_t instantiate_lock = PTHREAD_MUTEX_INITIALIZER;

static void exit_fix(void) {
    if (wrapped.finalize)
        wrapped.finalize();
}

#define RESOLVE(field)                                                                   \
    if (!(*(void **)&wrapped.field = dlsym(wrapped.handle, "fmi2" #field))) {              \
        snprintf(wrapped.error, sizeof wrapped.error, "%s has no fmi2%s", path, #field); \
        return;                                                                          \
    }

/* Open L1FMU_WRAPPED from this library's own folder and resolve what is forwarded. */
static void load_wrapped(void) {
    Dl_info info;
    char path[4096];
    if (!dladdr((void *)&load_wrapped, &info) || !info.dli_fname) {
        snprintf(wrapped.error, sizeof wrapped.error, "cannot find the layer's own path");
        return;
    }
    const char *slash = strrchr(info.dli_fname, '/');
    int folder = slash ? (int)(slash - info.dli_fname) : 1;
    snprintf(path, sizeof path, "%.*s/%s", folder, slash ? info.dli_fname : ".", L1FMU_WRAPPED);
    wrapped.handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!wrapped.handle) {
        snprintf(wrapped.error, sizeof wrapped.error, "%s", dlerror());
        return;
    }
    *(void **)&wrapped.finalize = dlsym(wrapped.handle, "finalizePythonInterpreter");
    RESOLVE(Instantiate) RESOLVE(FreeInstance) RESOLVE(SetDebugLogging)
    RESOLVE(SetupExperiment) RESOLVE(EnterInitializationMode) RESOLVE(ExitInitializationMode)
    RESOLVE(Terminate) RESOLVE(Reset) RESOLVE(GetReal) RESOLVE(GetInteger) RESOLVE(GetBoolean)
    RESOLVE(GetString) RESOLVE(SetReal) RESOLVE(SetInteger) RESOLVE(SetBoolean) RESOLVE(SetString)
    RESOLVE(GetFMUstate) RESOLVE(SetFMUstate) RESOLVE(FreeFMUstate) RESOLVE(SerializedFMUstateSize)
    RESOLVE(SerializeFMUstate) RESOLVE(DeSerializeFMUstate) RESOLVE(DoStep) RESOLVE(CancelStep)
    RESOLVE(GetStatus) RESOLVE(GetRealStatus) RESOLVE(GetIntegerStatus) RESOLVE(GetBooleanStatus)
    RESOLVE(GetStringStatus)
    atexit(exit_fix);
}

/* ---- choosing and starting Python (see the file comment) ------------------------------- */

#define STR_(x) #x
#define STR(x) STR_(x)
#define PY_WANT STR(PY_MAJOR_VERSION) "." STR(PY_MINOR_VERSION)
#define PROBE_TIMEOUT_S 30.0

extern char **environ;

/* What the layer calls in libpython, looked up by name: the layer does not link libpython. */
static struct {
    __typeof__(Py_IsInitialized) *IsInitialized;
    __typeof__(Py_GetVersion) *GetVersion;
    __typeof__(PyConfig_InitPythonConfig) *InitPythonConfig;
    __typeof__(PyConfig_SetBytesString) *SetBytesString;
    __typeof__(Py_InitializeFromConfig) *InitializeFromConfig;
    __typeof__(PyConfig_Clear) *Clear;
    __typeof__(PyStatus_Exception) *Exception;
    __typeof__(PyEval_SaveThread) *SaveThread;
} py;

static struct {
    char note[3072];  /* which interpreter runs the FMU, and why: logged at instantiation */
    char error[4096]; /* why none can: every fmi2Instantiate logs it and returns NULL */
} python;

#define LOOKUP(handle, field, name) (*(void **)&py.field = dlsym(handle, name))

/* Look up py's functions in handle; 1 if every one is there. */
static int lookup_python(void *handle) {
    return LOOKUP(handle, IsInitialized, "Py_IsInitialized") &&
           LOOKUP(handle, GetVersion, "Py_GetVersion") &&
           LOOKUP(handle, InitPythonConfig, "PyConfig_InitPythonConfig") &&
           LOOKUP(handle, SetBytesString, "PyConfig_SetBytesString") &&
           LOOKUP(handle, InitializeFromConfig, "Py_InitializeFromConfig") &&
           LOOKUP(handle, Clear, "PyConfig_Clear") &&
           LOOKUP(handle, Exception, "PyStatus_Exception") &&
           LOOKUP(handle, SaveThread, "PyEval_SaveThread");
}

/* Whether the looked-up libpython is of the minor version the layer was compiled for. */
static int python_version_ok(void) {
    const char *v = py.GetVersion();
    return strncmp(v, PY_WANT, strlen(PY_WANT)) == 0 && v[strlen(PY_WANT)] == '.';
}

static double monotonic_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* snprintf for diagnostics (a message cut at the end of its buffer is still useful). */
__attribute__((format(printf, 3, 4))) static void say(char *buffer, size_t size,
                                                      const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(buffer, size, format, args);
    va_end(args);
}

/* Append a "; "-separated item to a message buffer. */
static void append(char *buffer, size_t size, const char *text) {
    size_t used = strlen(buffer);
    say(buffer + used, size - used, "%s%s", used ? "; " : "", text);
}

/* Run "exe RESOURCES/l1fmu_boot.py RESOURCES" and read its answer line into out (stdin and
 * stderr are /dev/null). 0 if it answered; a child still running at the deadline is killed, so
 * this never hangs. */
static int probe(const char *exe, const char *resources, char *out, size_t n) {
    char boot[4096];
    say(boot, sizeof boot, "%s/l1fmu_boot.py", resources);
    int fds[2];
    if (pipe2(fds, O_CLOEXEC) != 0)
        return -1;
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
    char *argv[] = {(char *)exe, boot, (char *)resources, NULL};
    pid_t pid;
    int failed = posix_spawn(&pid, exe, &actions, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    double deadline = monotonic_s() + PROBE_TIMEOUT_S;
    size_t len = 0;
    while (!failed && len + 1 < n) {
        int left_ms = (int)((deadline - monotonic_s()) * 1000.0);
        struct pollfd p = {fds[0], POLLIN, 0};
        int r = left_ms > 0 ? poll(&p, 1, left_ms) : 0;
        if (r < 0 && errno == EINTR)
            continue;
        if (r <= 0)
            break;
        ssize_t k = read(fds[0], out + len, n - 1 - len);
        if (k < 0 && errno == EINTR)
            continue;
        if (k <= 0)
            break;
        len += (size_t)k;
    }
    close(fds[0]);
    out[len] = '\0';
    if (failed)
        return -1;
    int status;
    pid_t done;
    while ((done = waitpid(pid, &status, WNOHANG)) == 0 || (done < 0 && errno == EINTR)) {
        if (monotonic_s() > deadline) {
            kill(pid, SIGKILL);
            waitpid(pid, &status, 0);
            return -1;
        }
        nanosleep(&(struct timespec){0, 2000000}, NULL);
    }
    return len ? 0 : -1;
}

/* Start the looked-up libpython with program as its program name. */
static int start_python(const char *program) {
    PyConfig config;
    py.InitPythonConfig(&config);
    config.install_signal_handlers = 0;
    config.parse_argv = 0;
    PyStatus status = py.SetBytesString(&config, &config.program_name, program);
    if (!py.Exception(status))
        status = py.InitializeFromConfig(&config);
    py.Clear(&config);
    if (py.Exception(status)) {
        say(python.error, sizeof python.error, "l1fmu: starting Python %s failed: %s",
                 program, status.err_msg ? status.err_msg : "unknown error");
        return -1;
    }
    py.SaveThread();
    return 0;
}

/* Try one candidate interpreter. 1: it runs now (its executable is in program); 0: it cannot run
 * the FMU (why says so) and nothing was changed; -1: starting it failed (python.error). */
static int try_python(const char *exe, const char *resources, int loaded, char *program,
                      size_t program_size, char *why, size_t why_size) {
    char answer[4096];
    if (access(exe, X_OK) != 0) {
        say(why, why_size, "%s: %s", exe, strerror(errno));
        return 0;
    }
    if (probe(exe, resources, answer, sizeof answer) != 0) {
        say(why, why_size, "%s did not answer the probe %s/l1fmu_boot.py", exe, resources);
        return 0;
    }
    answer[strcspn(answer, "\n")] = '\0';
    char *lib = strncmp(answer, "ok\t", 3) == 0 ? strchr(answer + 3, '\t') : NULL;
    if (!lib) {
        say(why, why_size, "%s", strncmp(answer, "no\t", 3) == 0 ? answer + 3 : answer);
        return 0;
    }
    *lib++ = '\0';
    say(program, program_size, "%s", answer + 3);
    if (!loaded) {
        void *handle = dlopen(lib, RTLD_NOW | RTLD_GLOBAL);
        if (!handle) {
            say(why, why_size, "%s: cannot load %s: %s", exe, lib, dlerror());
            return 0;
        }
        if (!lookup_python(handle) || !python_version_ok()) {
            say(why, why_size, "%s: %s is no libpython %s", exe, lib, PY_WANT);
            dlclose(handle);
            return 0;
        }
    }
    return start_python(program) == 0 ? 1 : -1;
}

/* Choose the interpreter that runs the FMUs of this layer and start it, unless the process
 * runs one already; the outcome is in python.note or python.error (see the file comment). */
static void choose_python(void) {
    int loaded = dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL;
    if (loaded && !lookup_python(RTLD_DEFAULT)) {
        say(python.error, sizeof python.error, "l1fmu: the process's Python lacks %s",
            "functions this FMU calls (Python 3.8 or later has them)");
        return;
    }
    if (loaded && !python_version_ok()) {
        say(python.error, sizeof python.error, "l1fmu: this FMU needs CPython " PY_WANT
                 ", the process runs Python %.40s", py.GetVersion());
        return;
    }
    if (loaded && py.IsInitialized()) {
        say(python.note, sizeof python.note, "l1fmu: Python %.40s of the host process",
                 py.GetVersion());
        return;
    }
    Dl_info info;
    char resources[4096], program[4096], why[2048], tried[2048] = "";
    if (!dladdr((void *)&choose_python, &info) || !info.dli_fname || !strrchr(info.dli_fname, '/')) {
        say(python.error, sizeof python.error, "l1fmu: cannot find the layer's own path");
        return;
    }
    say(resources, sizeof resources, "%.*s/../../resources",
             (int)(strrchr(info.dli_fname, '/') - info.dli_fname), info.dli_fname);
    const char *chosen = getenv("L1FMU_PYTHON");
    if (chosen && *chosen) {
        int r = try_python(chosen, resources, loaded, program, sizeof program, why, sizeof why);
        if (r > 0)
            say(python.note, sizeof python.note, "l1fmu: Python %s (set by L1FMU_PYTHON)",
                     program);
        else if (r == 0)
            say(python.error, sizeof python.error,
                     "l1fmu: L1FMU_PYTHON=%s cannot run this FMU: %s", chosen, why);
        return;
    }
    const char *reason = "the interpreter that exported this FMU";
    int r = 0;
    if (access(L1FMU_PYTHON, F_OK) != 0) {
        say(why, sizeof why, "%s (%s) does not exist", L1FMU_PYTHON, reason);
        append(tried, sizeof tried, why);
    } else if ((r = try_python(L1FMU_PYTHON, resources, loaded, program, sizeof program, why,
                               sizeof why)) == 0) {
        append(tried, sizeof tried, why);
    }
    const char *path = getenv("PATH");
    int found = 0;
    for (const char *dir = path; r == 0 && dir && *dir;) {
        size_t len = strcspn(dir, ":");
        char exe[4096];
        say(exe, sizeof exe, "%.*s/python" PY_WANT, (int)len, dir);
        dir += len + (dir[len] == ':');
        if (len == 0 || access(exe, X_OK) != 0)
            continue;
        found = 1;
        reason = "the first python" PY_WANT " on PATH that can run this FMU";
        if ((r = try_python(exe, resources, loaded, program, sizeof program, why, sizeof why)) == 0)
            append(tried, sizeof tried, why);
    }
    if (r > 0) {
        say(python.note, sizeof python.note, "l1fmu: Python %s (%s%s%s)", program, reason,
                 tried[0] ? "; " : "", tried);
    } else if (r == 0) {
        if (!found) {
            say(why, sizeof why, "no python" PY_WANT " on PATH (%s)", path ? path : "unset");
            append(tried, sizeof tried, why);
        }
        say(python.error, sizeof python.error,
                 "l1fmu: no Python can run this FMU (it needs CPython " PY_WANT " with the "
                 "packages of documentation/externalDependencies.txt): %s", tried);
    }
}

/* ---- loading and unloading ------------------------------------------------------------- */

__attribute__((constructor)) static void layer_load(void) { choose_python(); }

__attribute__((destructor)) static void layer_unload(void) {
    if (wrapped.handle) {
        exit_fix();
        wrapped.finalize = NULL;
        dlclose(wrapped.handle);
        wrapped.handle = NULL;
    }
}

/* ---- logging ---------------------------------------------------------------------------- */

/* The host's logger with a fixed "%s" format: the text never acts as a format. */
static void host_log(const Instance *in, fmi2Status status, const char *category, const char *text) {
    if (in->host.logger)
        in->host.logger(in->host.componentEnvironment, in->name, status, category, "%s", text);
}

/* pythonfmu's messages: a format without arguments, formatted here (see the file comment). */
static void wrapped_log(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    (void)instance;
    const Instance *in = (const Instance *)env;
    if (in->refusal[0])
        return; /* pythonfmu's report of the refusal: the layer logs the reason instead */
    char text[8192];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    host_log(in, status, category, text);
}

static void set_categories(Instance *in, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    in->logging_on = on ? 1 : 0;
    in->log_errors = n == 0;
    for (size_t i = 0; i < n; i++)
        if (categories && categories[i] &&
            (!strcmp(categories[i], "logStatusError") || !strcmp(categories[i], "logAll")))
            in->log_errors = 1;
}

/* ---- forwarding ------------------------------------------------------------------------- */

/* The status of a forwarded call, made honest: Error where the Python side marked the call
 * failed or refused; Fatal stops all further forwarding. */
static fmi2Status settle(Instance *in, fmi2Status status) {
    if (status == fmi2Fatal)
        in->fatal = 1;
    double *ctl = in->plane.ctl;
    if (ctl && ctl[CTL_ERROR] != 0.0) {
        ctl[CTL_ERROR] = 0.0;
        if (status < fmi2Error)
            status = fmi2Error;
    }
    return status;
}

/* Forward a call to pythonfmu's instance, with this instance in the registration slot. */
#define FORWARD(fn, ...)                                                     \
    do {                                                                     \
        Instance *in_ = (Instance *)c;                                       \
        if (!in_)                                                            \
            return fmi2Error;                                                \
        if (in_->fatal)                                                      \
            return fmi2Fatal;                                                \
        Instance *prev_ = tls_current;                                       \
        tls_current = in_;                                                   \
        fmi2Status s_ = wrapped.fn(in_->inner, ##__VA_ARGS__);               \
        tls_current = prev_;                                                 \
        return settle(in_, s_);                                              \
    } while (0)

/* Register the calling instance's data plane; called by the Python side during a forwarded
 * call. Returns 0, or -1 when no forwarded call of this layer is running on this thread. */
LAYER_API int l1fmu_register(const l1fmu_plane *plane) {
    if (!tls_current)
        return -1;
    tls_current->plane = *plane;
    return 0;
}

/* Called by the Python side (l1fmu_boot) during fmi2Instantiate when the FMU's code cannot run
 * here: the instantiation logs this one line as its reason and returns NULL. */
LAYER_API void l1fmu_refuse(const char *message) {
    if (tls_current && message)
        snprintf(tls_current->refusal, sizeof tls_current->refusal, "%s", message);
}

/* Whether the data plane may serve a call of this instance now. */
static int fast(const Instance *in) {
    return in && !in->fatal && in->plane.kernel && in->plane.ctl[CTL_FAST] != 0.0;
}

/* ---- the FMI 2.0 co-simulation API -------------------------------------------------------- */

LAYER_API const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
LAYER_API const char *fmi2GetVersion(void) { return fmi2Version; }

LAYER_API fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                        fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                        const fmi2CallbackFunctions *functions,
                                        fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (python.error[0]) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "%s", python.error);
        return NULL;
    }
    if (loggingOn && functions && functions->logger)
        functions->logger(functions->componentEnvironment, instanceName, fmi2OK, "logAll", "%s",
                          python.note);
    pthread_once(&wrapped_once, load_wrapped);
    if (!wrapped.handle || wrapped.error[0]) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal,
                              "logStatusFatal", "l1fmu: cannot load pythonfmu's library: %s",
                              wrapped.error);
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in)
        return NULL;
    if (functions)
        in->host = *functions;
    in->mine = in->host;
    in->mine.logger = wrapped_log;
    in->mine.componentEnvironment = in;
    in->name = strdup(instanceName ? instanceName : "");
    set_categories(in, loggingOn, 0, NULL);
    Instance *prev = tls_current;
    tls_current = in;
    pthread_mutex_lock(&instantiate_lock);
    in->inner = wrapped.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                    &in->mine, visible, loggingOn);
    pthread_mutex_unlock(&instantiate_lock);
    tls_current = prev;
    if (!in->inner) {
        if (in->refusal[0])
            host_log(in, fmi2Error, "logStatusError", in->refusal);
        free(in->name);
        free(in);
        return NULL;
    }
    return in;
}

LAYER_API void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in)
        return;
    if (!in->fatal) {
        Instance *prev = tls_current;
        tls_current = in;
        wrapped.FreeInstance(in->inner);
        tls_current = prev;
    }
    free(in->name);
    free(in);
}

LAYER_API fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                                         const fmi2String categories[]) {
    if (c)
        set_categories((Instance *)c, loggingOn, n, categories);
    FORWARD(SetDebugLogging, loggingOn, n, categories);
}

LAYER_API fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                         fmi2Real tolerance, fmi2Real startTime,
                                         fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    FORWARD(SetupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
}

LAYER_API fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    FORWARD(EnterInitializationMode);
}
LAYER_API fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    FORWARD(ExitInitializationMode);
}
LAYER_API fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(Terminate); }
LAYER_API fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(CancelStep); }

LAYER_API fmi2Status fmi2Reset(fmi2Component c) {
    if (c)
        memset(&((Instance *)c)->plane, 0, sizeof(l1fmu_plane));
    FORWARD(Reset);
}

LAYER_API fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Real value[]) {
    Instance *in = (Instance *)c;
    if (fast(in)) {
        const l1fmu_plane *pl = &in->plane;
        size_t i = 0;
        for (; i < nvr; i++) {
            if ((int64_t)vr[i] >= pl->n_vr || pl->get_offset[vr[i]] < 0)
                break;
            value[i] = pl->values[pl->get_offset[vr[i]]];
        }
        if (i == nvr)
            return fmi2OK;
    }
    FORWARD(GetReal, vr, nvr, value);
}

LAYER_API fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Real value[]) {
    Instance *in = (Instance *)c;
    if (fast(in)) {
        const l1fmu_plane *pl = &in->plane;
        size_t i = 0;
        for (; i < nvr; i++)
            if ((int64_t)vr[i] >= pl->n_vr || pl->set_offset[vr[i]] < 0)
                break;
        if (i == nvr) {
            for (i = 0; i < nvr; i++)
                pl->values[pl->set_offset[vr[i]]] = value[i];
            return fmi2OK;
        }
    }
    FORWARD(SetReal, vr, nvr, value);
}

/* A native step: 1 if it ran (*status says how), 0 if the call must go to the Python side. */
static int native_step(Instance *in, double t, double h, fmi2Status *status) {
    const l1fmu_plane *pl = &in->plane;
    double *ctl = pl->ctl;
    double now = ctl[CTL_TIME];
    if (fabs(t - now) > TIME_EPS * fmax(1.0, fabs(now)) || !(h > 0.0) || !isfinite(h) ||
        t + h > ctl[CTL_STOP_LIMIT])
        return 0;
    for (int64_t k = 0; k < pl->n_inputs; k++)
        if (!isfinite(pl->values[pl->inputs[k]]))
            return 0;
    int32_t s = pl->kernel(t, h, pl->values, pl->n_values, pl->x, pl->n_x, pl->p, pl->n_p);
    if (s == STATUS_NEEDS_PREPARATION)
        return 0;
    for (int64_t k = 0; s == 0 && k < pl->n_outputs; k++)
        if (!isfinite(pl->values[pl->outputs[k]]))
            s = 1;
    if (s != 0) {
        ctl[CTL_FAST] = 0.0;
        ctl[CTL_KERNEL_STATUS] = s;
        if (in->logging_on && in->log_errors) {
            char text[1024];
            const char *what = s > 0 && s < pl->n_messages && pl->messages[s] ? pl->messages[s]
                                                                              : "kernel failure";
            snprintf(text, sizeof text, "doStep at t = %.9g failed: %s", t, what);
            host_log(in, fmi2Error, "logStatusError", text);
        }
        *status = fmi2Error;
        return 1;
    }
    ctl[CTL_TIME] = t + h;
    *status = fmi2OK;
    return 1;
}

LAYER_API fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                fmi2Real communicationStepSize,
                                fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *in = (Instance *)c;
    fmi2Status status;
    if (fast(in) && native_step(in, currentCommunicationPoint, communicationStepSize, &status))
        return status;
    FORWARD(DoStep, currentCommunicationPoint, communicationStepSize,
            noSetFMUStatePriorToCurrentPoint);
}

LAYER_API fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                    fmi2Integer value[]) {
    FORWARD(GetInteger, vr, nvr, value);
}
LAYER_API fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                    fmi2Boolean value[]) {
    FORWARD(GetBoolean, vr, nvr, value);
}
LAYER_API fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   fmi2String value[]) {
    FORWARD(GetString, vr, nvr, value);
}
LAYER_API fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                    const fmi2Integer value[]) {
    FORWARD(SetInteger, vr, nvr, value);
}
LAYER_API fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                    const fmi2Boolean value[]) {
    FORWARD(SetBoolean, vr, nvr, value);
}
LAYER_API fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2String value[]) {
    FORWARD(SetString, vr, nvr, value);
}

LAYER_API fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    FORWARD(GetFMUstate, state);
}
LAYER_API fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    FORWARD(SetFMUstate, state);
}
LAYER_API fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    FORWARD(FreeFMUstate, state);
}
LAYER_API fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    FORWARD(SerializedFMUstateSize, state, size);
}
LAYER_API fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte data[],
                                           size_t size) {
    FORWARD(SerializeFMUstate, state, data, size);
}
LAYER_API fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                             fmi2FMUstate *state) {
    FORWARD(DeSerializeFMUstate, data, size, state);
}

LAYER_API fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                                  size_t nu, const fmi2ValueReference z[], size_t nz,
                                                  const fmi2Real dv[], fmi2Real dz[]) {
    (void)c, (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return fmi2Error;
}
LAYER_API fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                                 size_t nvr, const fmi2Integer order[],
                                                 const fmi2Real value[]) {
    (void)c, (void)vr, (void)nvr, (void)order, (void)value;
    return fmi2Error;
}
LAYER_API fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                                  size_t nvr, const fmi2Integer order[],
                                                  fmi2Real value[]) {
    (void)c, (void)vr, (void)nvr, (void)order, (void)value;
    return fmi2Error;
}

LAYER_API fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    FORWARD(GetStatus, s, value);
}
LAYER_API fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    FORWARD(GetRealStatus, s, value);
}
LAYER_API fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s,
                                          fmi2Integer *value) {
    FORWARD(GetIntegerStatus, s, value);
}
LAYER_API fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s,
                                          fmi2Boolean *value) {
    FORWARD(GetBooleanStatus, s, value);
}
LAYER_API fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s,
                                         fmi2String *value) {
    FORWARD(GetStringStatus, s, value);
}
