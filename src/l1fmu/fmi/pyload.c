/* l1fmu_pyload: makes a pythonfmu FMU binary loadable by a native FMI host.
 *
 * `l1fmu export` compiles this file, copies it next to the FMU binary and adds it as a
 * DT_NEEDED entry of that binary (runpath $ORIGIN). Because this library itself links
 * libpython (DT_NEEDED + runpath to libpython's folder), the dynamic loader maps libpython
 * before resolving the wrapper's Py* symbols. The constructor then
 *   1. re-opens libpython with RTLD_GLOBAL, so that Python's extension modules (math, numpy)
 *      find the Py* symbols even though hosts dlopen FMUs with RTLD_LOCAL;
 *   2. if no interpreter runs yet (a native host, not a Python process such as fmpy), starts
 *      one whose program name is the exporting environment's python (L1FMU_PYTHON), so that
 *      it sees that environment's site-packages, with signal handlers left to the host, and
 *      releases the GIL (pythonfmu takes it with PyGILState_Ensure on every call).
 * l1fmu_arm_exit_fix() works around pythonfmu 0.7.0's double release at exit (issue #229):
 * it registers an atexit handler that runs the wrapper's finalizer before the static
 * destructors do. The FMU's Python code calls it on every instantiation, in any host (the
 * double release corrupts the heap of Python hosts too).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <link.h>
#include <stdio.h>
#include <stdlib.h>

#ifndef L1FMU_LIBPYTHON
#error "define L1FMU_LIBPYTHON"
#endif
#ifndef L1FMU_PYTHON
#error "define L1FMU_PYTHON"
#endif

__attribute__((constructor)) static void l1fmu_pyload(void) {
    if (!dlopen(L1FMU_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD) &&
        !dlopen(L1FMU_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL))
        fprintf(stderr, "l1fmu_pyload: cannot load %s: %s\n", L1FMU_LIBPYTHON, dlerror());
    if (Py_IsInitialized())
        return;
    const char *exe = getenv("L1FMU_PYTHON");
    if (!exe || !*exe)
        exe = L1FMU_PYTHON;
    PyConfig config;
    PyConfig_InitPythonConfig(&config);
    config.install_signal_handlers = 0;
    config.parse_argv = 0;
    PyStatus status = PyConfig_SetBytesString(&config, &config.program_name, exe);
    if (!PyStatus_Exception(status))
        status = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(status)) {
        fprintf(stderr, "l1fmu_pyload: starting Python (%s) failed: %s\n", exe,
                status.err_msg ? status.err_msg : "unknown error");
        return;
    }
    PyEval_SaveThread();
}

static int run_finalizers(struct dl_phdr_info *info, size_t size, void *data) {
    (void)size;
    (void)data;
    if (!info->dlpi_name || !*info->dlpi_name)
        return 0;
    void *handle = dlopen(info->dlpi_name, RTLD_LAZY | RTLD_NOLOAD);
    if (!handle)
        return 0;
    void (*finalize)(void) = (void (*)(void))dlsym(handle, "finalizePythonInterpreter");
    if (finalize)
        finalize();
    dlclose(handle);
    return 0;
}

static void exit_fix(void) { dl_iterate_phdr(run_finalizers, NULL); }

void l1fmu_arm_exit_fix(void) {
    static int armed = 0;
    if (!armed) {
        armed = 1;
        atexit(exit_fix);
    }
}
