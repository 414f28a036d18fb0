/* fmi2_python.c: the native FMI layer's embedded interpreter.
 *
 * The interpreter of the process is used when there is one (a Python host); otherwise
 * the libpython recorded at build time (or $FLEXARM_LIBPYTHON) is loaded (RTLD_GLOBAL)
 * and initialized, after checking that its home holds a standard library (a bad home
 * would abort the process).  An interpreter started here is never finalized.  No Python
 * symbol is linked: all are looked up at run time.  Every Python call takes the GIL; no
 * C lock is held while waiting for it.  Nothing is cached on failure. */
#include "fmi2_layer.h"

PyApi py;
static pthread_mutex_t py_lock = PTHREAD_MUTEX_INITIALIZER;  /* loading, initializing */
int py_api = 0;                     /* API resolved */
int py_started = 0;                 /* the interpreter was started here (a C host) */
static PyObject *boot = NULL;       /* the bootstrap module (a strong reference; set and
                                       read with the GIL held) */
static int boot_busy = 0;           /* a thread is making the bootstrap (GIL held) */
static PyObject *exc_interrupt = NULL;   /* PyExc_KeyboardInterrupt */

/* The bootstrap (flexarm_fmi/boot.py, embedded by the build as BOOT_SRC): imports the
 * slave's module and the packages it carries under the build's own names from the
 * resources folder, without changing sys.path, and creates a slave. */
#include "fmi2_boot.h"

/* one bootstrap per build (FLEXARM_MODULE carries the build's source tag) */
#define BOOT_NAME "_flexarm_fmi_boot_" FLEXARM_MODULE

static int resolve(void *lib, char *err, size_t n) {
#define SYM(field, name) \
    if (!(*(void **)&py.field = dlsym(lib, name))) { \
        snprintf(err, n, "symbol %s not found in libpython", name); \
        return 0; }
    SYM(IsInitialized, "Py_IsInitialized")
    SYM(InitializeEx, "Py_InitializeEx")
    SYM(EvalSaveThread, "PyEval_SaveThread")
    SYM(GILEnsure, "PyGILState_Ensure")
    SYM(GILRelease, "PyGILState_Release")
    SYM(DecodeLocale, "Py_DecodeLocale")
    SYM(GetVersion, "Py_GetVersion")
    SYM(CompileString, "Py_CompileString")
    SYM(ExecCodeModule, "PyImport_ExecCodeModule")
    SYM(GetModuleDict, "PyImport_GetModuleDict")
    SYM(DictGetItemString, "PyDict_GetItemString")
    SYM(CallMethod, "PyObject_CallMethod")
    SYM(GetAttrString, "PyObject_GetAttrString")
    SYM(LongAsLong, "PyLong_AsLong")
    SYM(LongAsVoidPtr, "PyLong_AsVoidPtr")
    SYM(BytesAsString, "PyBytes_AsString")
    SYM(BytesSize, "PyBytes_Size")
    SYM(BytesFromStringAndSize, "PyBytes_FromStringAndSize")
    SYM(ErrOccurred, "PyErr_Occurred")
    SYM(ErrFetch, "PyErr_Fetch")
    SYM(ErrNormalize, "PyErr_NormalizeException")
    SYM(ErrClear, "PyErr_Clear")
    SYM(ErrGivenMatches, "PyErr_GivenExceptionMatches")
    SYM(ErrSetInterrupt, "PyErr_SetInterrupt")
    SYM(ObjectStr, "PyObject_Str")
    SYM(UnicodeAsUTF8, "PyUnicode_AsUTF8")
    SYM(DecRef, "Py_DecRef")
    SYM(IncRef, "Py_IncRef")
    SYM(RestoreThread, "PyEval_RestoreThread")
#undef SYM
    *(void **)&py.PreConfigInitPython = dlsym(lib, "PyPreConfig_InitPythonConfig");
    *(void **)&py.PreInitialize = dlsym(lib, "Py_PreInitialize");
    *(void **)&py.ConfigInitPython = dlsym(lib, "PyConfig_InitPythonConfig");
    *(void **)&py.InitializeFromConfig = dlsym(lib, "Py_InitializeFromConfig");
    *(void **)&py.ConfigClear = dlsym(lib, "PyConfig_Clear");
    PyObject **ki = (PyObject **)dlsym(lib, "PyExc_KeyboardInterrupt");
    if (!ki) { snprintf(err, n, "symbol PyExc_KeyboardInterrupt not found in libpython"); return 0; }
    exc_interrupt = *ki;
    *(void **)&py.SetPythonHome = dlsym(lib, "Py_SetPythonHome");   /* optional */
    return 1;
}

const char *env_or(const char *name, const char *fallback) {
    const char *v = getenv(name);
    return (v && *v) ? v : fallback;
}

/* The text of the pending Python exception (cleared), into buf; *interrupt (if given)
 * says whether it was a KeyboardInterrupt. */
void fetch_error_kind(char *buf, size_t n, int *interrupt) {
    PyObject *t = NULL, *v = NULL, *tb = NULL, *s;
    const char *text = NULL;
    if (interrupt) *interrupt = 0;
    if (!py.ErrOccurred()) { snprintf(buf, n, "unknown Python error"); return; }
    py.ErrFetch(&t, &v, &tb);
    py.ErrNormalize(&t, &v, &tb);
    if (interrupt && t && py.ErrGivenMatches(t, exc_interrupt)) *interrupt = 1;
    s = v ? py.ObjectStr(v) : NULL;
    if (s) text = py.UnicodeAsUTF8(s);
    snprintf(buf, n, "%s", text && *text ? text
             : (interrupt && *interrupt) ? "KeyboardInterrupt" : "unprintable Python exception");
    if (!text) py.ErrClear();
    if (s) py.DecRef(s);
    if (t) py.DecRef(t);
    if (v) py.DecRef(v);
    if (tb) py.DecRef(tb);
}

void fetch_error(char *buf, size_t n) { fetch_error_kind(buf, n, NULL); }

/* Whether `home` (PYTHONHOME syntax: prefix[:exec_prefix]) holds the standard library of
 * the Python `version` ("3.11.2 ..."): Py_InitializeEx aborts the process without it. */
static int home_has_stdlib(const char *home, const char *version, char *err, size_t n) {
    char prefix[2048], path[2300];
    int major = 0, minor = 0;
    snprintf(prefix, sizeof prefix, "%s", home);
    char *colon = strchr(prefix, ':');
    if (colon) *colon = 0;
    if (sscanf(version, "%d.%d", &major, &minor) != 2) return 1;   /* cannot tell */
    snprintf(path, sizeof path, "%s/lib/python%d.%d/encodings/__init__.py", prefix, major,
             minor);
    FILE *f = fopen(path, "r");
    if (f) { fclose(f); return 1; }
    snprintf(err, n, "the Python home '%s' has no standard library of Python %d.%d (no %s): "
             "unset PYTHONHOME, or set FLEXARM_PYTHONHOME to the prefix of that Python "
             "(FLEXARM_LIBPYTHON chooses another libpython)", home, major, minor, path);
    return 0;
}

/* Why the interpreter could not be started in this process, once it has been tried: a
 * failed initialization cannot be repeated (empty: not tried, or it worked). */
static char py_broken[700];

/* Start the interpreter (py_lock held), in UTF-8 mode (file names are UTF-8 whatever
 * the host's locale: a C host often runs under the C locale, where Python would use
 * ASCII) and without signal handlers.  With Python 3.8-3.13 through PyPreConfig and
 * PyConfig, whose failures come back as a PyStatus (Py_InitializeEx would abort the
 * host process); 1, or 0 with a message. */
static int start_python(char *err, size_t n) {
    int major = 0, minor = 0;
    if (py_broken[0]) {
        snprintf(err, n, "%s; a Python that failed to start cannot be started again in "
                 "this process: fix the environment and restart the host", py_broken);
        return 0;
    }
    sscanf(py.GetVersion(), "%d.%d", &major, &minor);
    if (!(py.PreConfigInitPython && py.PreInitialize && py.ConfigInitPython
          && py.InitializeFromConfig && py.ConfigClear && major == 3 && minor >= 8
          && minor <= 13)) {
        int *utf8 = (int *)dlsym(RTLD_DEFAULT, "Py_UTF8Mode");
        if (utf8) *utf8 = 1;
        else setenv("PYTHONUTF8", "1", 0);
        py.InitializeEx(0);                            /* no signal handlers */
        return 1;
    }
    int pre[32] = {0};                 /* PyPreConfig: 10 ints on Linux, utf8_mode 8th */
    py.PreConfigInitPython(pre);
    pre[7] = 1;
    PyStatusT st = py.PreInitialize(pre);
    if (st.type == 0) {
        static double config[2048];    /* PyConfig (under 1 KB in 3.8-3.13), aligned */
        memset(config, 0, sizeof config);
        py.ConfigInitPython(config);
        ((int *)config)[4] = 0;        /* install_signal_handlers, 5th int since 3.8 */
        st = py.InitializeFromConfig(config);
        py.ConfigClear(config);
    }
    if (st.type == 0) return 1;
    snprintf(py_broken, sizeof py_broken, "Python %d.%d could not be started: %s%s%s", major,
             minor, st.func ? st.func : "", st.func ? ": " : "",
             st.err_msg ? st.err_msg : "exit requested");
    snprintf(err, n, "%s (check PYTHONHOME, PYTHONPATH, FLEXARM_PYTHONHOME)", py_broken);
    return 0;
}

/* Make the API, an interpreter and the bootstrap available: 1, or 0 with a message in
 * err.  Nothing is cached on failure: a later call retries (a fixed environment works in
 * the same process).  No C lock is held while waiting for the GIL. */
int python_ready(char *err, size_t n) {
    pthread_mutex_lock(&py_lock);
    if (!py_api) {
        /* a Python already in the process (a Python host, or an executable that contains
         * Python statically): use it, never load a second libpython */
        void *lib = RTLD_DEFAULT;
        if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
            const char *path = env_or("FLEXARM_LIBPYTHON", FLEXARM_LIBPYTHON);
            lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
            if (!lib) {
                snprintf(err, n, "cannot load libpython '%s' (%s); set FLEXARM_LIBPYTHON to "
                         "the path of a libpython3.x.so", path, dlerror());
                pthread_mutex_unlock(&py_lock);
                return 0;
            }
        }
        if (!resolve(lib, err, n)) { pthread_mutex_unlock(&py_lock); return 0; }
        py_api = 1;
    }
    if (!py.IsInitialized()) {
        /* started here: the home is the one recorded at build time unless overridden */
        const char *home = getenv("FLEXARM_PYTHONHOME");
        if (!(home && *home)) home = getenv("PYTHONHOME");
        if (!(home && *home)) home = FLEXARM_PYTHONHOME;
        if (home && *home && !home_has_stdlib(home, py.GetVersion(), err, n)) {
            pthread_mutex_unlock(&py_lock);
            return 0;
        }
        if (home && *home) {
            wchar_t *w = py.DecodeLocale(home, NULL);   /* kept: Python keeps the pointer */
            if (w && py.SetPythonHome) py.SetPythonHome(w);
            else setenv("PYTHONHOME", home, 1);
        }
        if (!start_python(err, n)) { pthread_mutex_unlock(&py_lock); return 0; }
        py_started = 1;
        py.EvalSaveThread();                           /* release the GIL; never finalized */
    }
    pthread_mutex_unlock(&py_lock);
    /* the bootstrap, made once under the GIL; a thread that finds another one making it
     * (its body imports, so the GIL may pass) waits without holding the GIL */
    for (;;) {
        PyGILState g = py.GILEnsure();
        if (boot) { py.GILRelease(g); return 1; }
        if (boot_busy) {
            /* released even when this thread held the GIL before (a PyDLL caller) */
            void *ts = py.EvalSaveThread();
            struct timespec pause = {0, 1000000};
            nanosleep(&pause, NULL);
            py.RestoreThread(ts);
            py.GILRelease(g);
            continue;
        }
        boot_busy = 1;
        PyObject *mods = py.GetModuleDict();
        PyObject *b = py.DictGetItemString(mods, BOOT_NAME);  /* this build's, loaded before */
        if (!b) {
            PyObject *code = py.CompileString(BOOT_SRC, "<" BOOT_NAME ">", Py_file_input);
            PyObject *m = code ? py.ExecCodeModule(BOOT_NAME, code) : NULL;
            if (code) py.DecRef(code);
            if (!m) {
                char msg[800];
                fetch_error(msg, sizeof msg);
                snprintf(err, n, "bootstrap failed: %s", msg);
            } else {
                py.DecRef(m);                              /* sys.modules keeps it */
                b = py.DictGetItemString(mods, BOOT_NAME);
            }
        }
        if (b) py.IncRef(b);           /* ours: a host may remove it from sys.modules */
        boot = b;
        boot_busy = 0;
        py.GILRelease(g);
        return boot != NULL;
    }
}

PyObject *boot_module(void) { return boot; }

/* A Python call into the slave failed outside the slave's own error handling (the
 * slave never raises; GIL held, the exception pending): a KeyboardInterrupt (Ctrl-C
 * while the slave ran) is handed back to the host by report_failure (the signal is
 * raised again, so a Python host sees KeyboardInterrupt as the call returns) and gives
 * fmi2Error; anything else means the interpreter or the slave is broken: fmi2Fatal, the
 * instance is unusable (only fmi2FreeInstance).  The caller calls report_failure once
 * it has released the GIL. */
fmi2Status slave_failed(Instance *I, const char *what) {
    char msg[1024];
    int interrupt = 0;
    fetch_error_kind(msg, sizeof msg, &interrupt);
    if (interrupt) {
        snprintf(I->pending, sizeof I->pending, "%s: interrupted (KeyboardInterrupt): the "
                 "call did not complete", what);
        I->pending_interrupt = 1;
        if (I->state != Fatal) I->state = Error;
        return I->pending_status = fmi2Error;
    }
    I->state = Fatal;
    snprintf(I->pending, sizeof I->pending, "%s: the Python slave failed outside its error "
             "handling (%s); the instance cannot continue: free it", what, msg);
    return I->pending_status = fmi2Fatal;
}

/* After the GIL is released: log what slave_failed found (the host's logger never runs
 * under the GIL), then hand a KeyboardInterrupt back to the host (raised again in its
 * main thread at its next Python instruction: no more messages in this call, since the
 * logger may be Python). */
void report_failure(Instance *I) {
    if (!I->pending[0]) return;
    logf_(I, I->pending_status, "%s", I->pending);
    I->pending[0] = 0;
    if (I->pending_interrupt) {
        I->pending_interrupt = 0;
        py.ErrSetInterrupt();          /* async-signal-safe: no GIL needed */
        I->interrupted = 1;
    }
}

/* Call a slave method returning a status int; the GIL is taken here.  A Python-level
 * failure of the call itself (the slave never raises) is slave_failed. */
fmi2Status call_slave(Instance *I, const char *method, const char *fmt, ...) {
    /* only the argument patterns used below: "", "i", "dd", "did" */
    PyGILState g = py.GILEnsure();
    PyObject *r;
    va_list ap;
    va_start(ap, fmt);
    if (!strcmp(fmt, "dd")) {
        double a = va_arg(ap, double), b = va_arg(ap, double);
        r = py.CallMethod(I->slave, method, "dd", a, b);
    } else if (!strcmp(fmt, "did")) {
        double a = va_arg(ap, double);
        int b = va_arg(ap, int);
        double d = va_arg(ap, double);
        r = py.CallMethod(I->slave, method, "did", a, b, d);
    } else if (!strcmp(fmt, "i")) {
        int a = va_arg(ap, int);
        r = py.CallMethod(I->slave, method, "i", a);
    } else {
        r = py.CallMethod(I->slave, method, NULL);
    }
    va_end(ap);
    long s = 3;
    if (r) {
        s = py.LongAsLong(r);
        py.DecRef(r);
        if (s == -1 && py.ErrOccurred()) r = NULL;
    }
    if (!r) {
        fmi2Status st = slave_failed(I, method);
        py.GILRelease(g);
        report_failure(I);
        return st;
    }
    py.GILRelease(g);
    return (s >= 0 && s <= 3) ? (fmi2Status)s : fmi2Error;
}

