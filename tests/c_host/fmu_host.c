/*
 * fmu_host: a minimal FMI 2.0 co-simulation importer written in plain C.
 *
 * Why: it loads an FMU the way a non-Python simulation tool does (dlopen of the
 * binary, no Python in the host), which proves that an FMU does not depend on
 * running inside a Python importer such as fmpy.
 *
 * Usage:
 *   fmu_host UNZIPPED_FMU_DIR MODEL_IDENTIFIER STEP_SIZE N_STEPS [vr=value ...] [--print vr1,vr2,...]
 *
 * Sequence: dlopen DIR/binaries/linux64/MODEL_IDENTIFIER.so, fmi2Instantiate
 * (GUID read from DIR/modelDescription.xml, resources as file:// URI),
 * fmi2SetupExperiment(t0 = 0), fmi2EnterInitializationMode, fmi2SetReal for each
 * vr=value, fmi2ExitInitializationMode, then N_STEPS times fmi2DoStep(k*h, h)
 * followed by one CSV line "t,v1,v2,..." on stdout (t = (k+1)*h, values of the
 * --print Real value references), fmi2Terminate, fmi2FreeInstance, dlclose.
 * Exit status is 0 only if every FMI call returned fmi2OK (2: usage/loading error or
 * a failed fmi2Instantiate, whose last line repeats the first error the FMU logged;
 * 3: an FMI call did not return fmi2OK).
 *
 * pythonfmu FMUs do not link libpython: the libpython symbols must already be
 * global in the process, e.g. LD_PRELOAD=/path/to/libpython3.X.so (see README.md).
 *
 * Build: cc -std=c99 -O2 -o fmu_host fmu_host.c -ldl
 */
#define _XOPEN_SOURCE 700 /* realpath, strdup */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* ---- the few FMI 2.0 types needed (fmi2TypesPlatform.h / fmi2FunctionTypes.h) ---- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*fmi2InstantiateTYPE)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                             const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef void (*fmi2FreeInstanceTYPE)(fmi2Component);
typedef fmi2Status (*fmi2SetupExperimentTYPE)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*fmi2EnterInitializationModeTYPE)(fmi2Component);
typedef fmi2Status (*fmi2ExitInitializationModeTYPE)(fmi2Component);
typedef fmi2Status (*fmi2TerminateTYPE)(fmi2Component);
typedef fmi2Status (*fmi2SetRealTYPE)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
typedef fmi2Status (*fmi2GetRealTYPE)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
typedef fmi2Status (*fmi2DoStepTYPE)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);

static const char *status_name(fmi2Status s)
{
    static const char *names[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};
    return (s >= fmi2OK && s <= fmi2Pending) ? names[s] : "?";
}

/* The first message the FMU logged with fmi2Error or worse: the reason of a failed call. */
static char first_error[4096];

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    char text[sizeof first_error];
    va_list args;
    (void)env;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    fprintf(stderr, "[%s] %s (%s): %s\n", status_name(status), instance ? instance : "?",
            category ? category : "", text);
    if (status >= fmi2Error && !first_error[0]) snprintf(first_error, sizeof first_error, "%s", text);
}

/* Every exit is _exit after a flush: once pythonfmu is loaded, exit() may abort (see the end of main). */
static void leave(int status)
{
    fflush(NULL);
    _exit(status);
}

static void die(const char *fmt, ...)
{
    va_list args;
    fputs("fmu_host: ", stderr);
    va_start(args, fmt);
    vfprintf(stderr, fmt, args);
    va_end(args);
    fputc('\n', stderr);
    leave(2);
}

#define CHECK(call)                                                                     \
    do {                                                                                \
        fmi2Status st_ = (call);                                                        \
        if (st_ != fmi2OK) {                                                            \
            fprintf(stderr, "fmu_host: %s returned fmi2%s\n", #call, status_name(st_)); \
            leave(3);                                                                   \
        }                                                                               \
    } while (0)

static void *sym(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    if (!p) die("dlsym(%s): %s", name, dlerror());
    return p;
}

/* Read the guid="..." attribute of modelDescription.xml (simple string search). */
static char *read_guid(const char *dir)
{
    char path[2 * PATH_MAX];
    if (snprintf(path, sizeof path, "%s/modelDescription.xml", dir) >= (int)sizeof path) die("path too long");
    FILE *f = fopen(path, "rb");
    if (!f) die("cannot open %s", path);
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *xml = malloc((size_t)n + 1);
    if (!xml || fread(xml, 1, (size_t)n, f) != (size_t)n) die("cannot read %s", path);
    xml[n] = '\0';
    fclose(f);
    char *p = strstr(xml, " guid=\"");
    if (!p) die("no guid attribute in %s", path);
    p += strlen(" guid=\"");
    char *end = strchr(p, '"');
    if (!end) die("unterminated guid in %s", path);
    *end = '\0';
    char *guid = strdup(p);
    free(xml);
    return guid;
}

/* Parse "1,2,3" into value references; returns the count. */
static size_t parse_vrs(const char *list, fmi2ValueReference *out, size_t max)
{
    size_t n = 0;
    const char *p = list;
    while (*p) {
        char *end;
        unsigned long v = strtoul(p, &end, 10);
        if (end == p || n == max) die("bad --print list '%s'", list);
        out[n++] = (fmi2ValueReference)v;
        p = (*end == ',') ? end + 1 : end;
        if (*end && *end != ',') die("bad --print list '%s'", list);
    }
    return n;
}

#define MAX_VARS 1024

/* The command line: the Reals to set (vr=value) and the value references to print. */
typedef struct {
    fmi2ValueReference set_vr[MAX_VARS], print_vr[MAX_VARS];
    fmi2Real set_val[MAX_VARS];
    size_t n_set, n_print;
    int no_free; /* --no-free: end after fmi2Terminate (see main) */
} Args;

static void parse_args(int argc, char **argv, Args *a)
{
    char *end;
    for (int i = 5; i < argc; i++) {
        if (strcmp(argv[i], "--print") == 0) {
            if (++i >= argc) die("--print needs a list of value references");
            a->n_print = parse_vrs(argv[i], a->print_vr, MAX_VARS);
            continue;
        }
        if (strcmp(argv[i], "--no-free") == 0) {
            a->no_free = 1;
            continue;
        }
        char *eq = strchr(argv[i], '=');
        if (!eq || a->n_set == MAX_VARS) die("bad argument '%s' (expected vr=value)", argv[i]);
        a->set_vr[a->n_set] = (fmi2ValueReference)strtoul(argv[i], &end, 10);
        if (end != eq) die("bad value reference in '%s'", argv[i]);
        a->set_val[a->n_set] = strtod(eq + 1, &end);
        if (*end || end == eq + 1) die("bad value in '%s'", argv[i]);
        a->n_set++;
    }
}

int main(int argc, char **argv)
{
    if (argc < 5) {
        fprintf(stderr, "usage: %s UNZIPPED_FMU_DIR MODEL_IDENTIFIER STEP_SIZE N_STEPS [vr=value ...] [--print vr1,vr2] [--no-free]\n",
                argv[0]);
        return 2;
    }
    char dir[PATH_MAX];
    if (!realpath(argv[1], dir)) die("no such directory: %s", argv[1]);
    const char *model_id = argv[2];
    char *end;
    double h = strtod(argv[3], &end);
    if (*end || !(h > 0)) die("bad STEP_SIZE '%s'", argv[3]);
    long n_steps = strtol(argv[4], &end, 10);
    if (*end || n_steps < 0) die("bad N_STEPS '%s'", argv[4]);
    static Args a;
    parse_args(argc, argv, &a);
    static fmi2Real print_val[MAX_VARS];

    char lib_path[2 * PATH_MAX], resources[2 * PATH_MAX], uri[6 * PATH_MAX + 8];
    if (snprintf(lib_path, sizeof lib_path, "%s/binaries/linux64/%s.so", dir, model_id) >= (int)sizeof lib_path ||
        snprintf(resources, sizeof resources, "%s/resources", dir) >= (int)sizeof resources)
        die("path too long");
    /* file:// + absolute path; only spaces are escaped (%20), which is what pythonfmu decodes. */
    size_t u = (size_t)sprintf(uri, "file://");
    for (const char *c = resources; *c; c++) {
        if (*c == ' ') u += (size_t)sprintf(uri + u, "%%20");
        else uri[u++] = *c;
    }
    uri[u] = '\0';

    void *lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) die("dlopen(%s): %s", lib_path, dlerror());

    fmi2InstantiateTYPE instantiate = (fmi2InstantiateTYPE)sym(lib, "fmi2Instantiate");
    fmi2FreeInstanceTYPE free_instance = (fmi2FreeInstanceTYPE)sym(lib, "fmi2FreeInstance");
    fmi2SetupExperimentTYPE setup = (fmi2SetupExperimentTYPE)sym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE enter_init = (fmi2EnterInitializationModeTYPE)sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE exit_init = (fmi2ExitInitializationModeTYPE)sym(lib, "fmi2ExitInitializationMode");
    fmi2TerminateTYPE terminate = (fmi2TerminateTYPE)sym(lib, "fmi2Terminate");
    fmi2SetRealTYPE set_real = (fmi2SetRealTYPE)sym(lib, "fmi2SetReal");
    fmi2GetRealTYPE get_real = (fmi2GetRealTYPE)sym(lib, "fmi2GetReal");
    fmi2DoStepTYPE do_step = (fmi2DoStepTYPE)sym(lib, "fmi2DoStep");

    char *guid = read_guid(dir);
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate(model_id, fmi2CoSimulation, guid, uri, &callbacks, 0, 1);
    if (!c && first_error[0]) die("%s: fmi2Instantiate failed: %s", model_id, first_error);
    if (!c) die("%s: fmi2Instantiate failed and logged no reason (guid %s, resources %s)", model_id, guid, uri);

    CHECK(setup(c, 0, 0.0, 0.0, 0, 0.0));
    CHECK(enter_init(c));
    if (a.n_set) CHECK(set_real(c, a.set_vr, a.n_set, a.set_val));
    CHECK(exit_init(c));

    for (long k = 0; k < n_steps; k++) {
        CHECK(do_step(c, (double)k * h, h, 1));
        if (a.n_print) CHECK(get_real(c, a.print_vr, a.n_print, print_val));
        printf("%.17g", (double)(k + 1) * h);
        for (size_t i = 0; i < a.n_print; i++) printf(",%.17g", print_val[i]);
        putchar('\n');
    }
    fflush(stdout);

    CHECK(terminate(c));
    if (a.no_free) { /* an FMU container of several pythonfmu FMUs frees and unloads them one by
                      * one: unloading the first finalises their shared interpreter and the next
                      * fmi2FreeInstance segfaults in PyGILState_Ensure (tests/test_containers.py) */
        fflush(NULL);
        _exit(0);
    }
    free_instance(c);
    if (dlclose(lib) != 0) die("dlclose: %s", dlerror());
    free(guid);
    /* _exit, not return: pythonfmu 0.7.0 stays loaded after dlclose (its STB_GNU_UNIQUE symbols pin it) and its
     * ELF destructor finalizePythonInterpreter() then runs at process exit *after* the C++ static
     * destructors already destroyed its shared_ptr<PyState>; that use-after-free corrupts the heap and
     * the process aborts at exit ("free(): corrupted unsorted chunks", seen with numpy loaded). */
    fflush(NULL);
    _exit(0);
}
