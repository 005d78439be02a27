/* A minimal C FMI 2.0 co-simulation host (tests/test_c_hosts.py): dlopen RTLD_LOCAL like any C
 * importer, print every logged message, instantiate, initialise, step, free.
 * usage: c_host BINARY.so GUID RESOURCE_URI STEPS STEP_SIZE [LOGGING_ON=1] (fmi2Instantiate's loggingOn)
 * exit: 0 ok, 2 dlopen failed, 3 instantiation failed, 4 a call failed. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *(*inst_t)(const char *, int, const char *, const char *, const void *, int, int);
typedef int (*setup_t)(void *, int, double, double, int, double);
typedef int (*comp_t)(void *);
typedef int (*step_t)(void *, double, double, int);
typedef void (*free_t)(void *);

static void logger(void *env, const char *inst, int status, const char *cat, const char *msg, ...) {
    va_list ap;
    (void)env;
    va_start(ap, msg);
    fprintf(stderr, "LOG [%s] status=%d category=%s: ", inst ? inst : "", status, cat ? cat : "");
    vfprintf(stderr, msg, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

struct callbacks { void *logger, *alloc, *free, *step_finished, *env; };

int main(int argc, char **argv) {
    if (argc != 6 && argc != 7) {
        fprintf(stderr, "usage: c_host BINARY.so GUID RESOURCE_URI STEPS STEP_SIZE [LOGGING_ON=1]\n");
        return 1;
    }
    int logging_on = argc == 7 ? atoi(argv[6]) : 1;
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!h) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 2; }
    inst_t inst = (inst_t)dlsym(h, "fmi2Instantiate");
    setup_t setup = (setup_t)dlsym(h, "fmi2SetupExperiment");
    comp_t enter = (comp_t)dlsym(h, "fmi2EnterInitializationMode");
    comp_t exit_ = (comp_t)dlsym(h, "fmi2ExitInitializationMode");
    step_t step = (step_t)dlsym(h, "fmi2DoStep");
    comp_t term = (comp_t)dlsym(h, "fmi2Terminate");
    free_t fr = (free_t)dlsym(h, "fmi2FreeInstance");
    struct callbacks cb = {(void *)logger, (void *)calloc, (void *)free, NULL, NULL};
    void *c = inst("instance", 1 /* fmi2CoSimulation */, argv[2], argv[3], &cb, 0, logging_on);
    if (!c) { fprintf(stderr, "fmi2Instantiate returned NULL\n"); return 3; }
    int n = atoi(argv[4]);
    double hstep = atof(argv[5]), t = 0.0;
    if (setup(c, 0, 0.0, 0.0, 0, 0.0) || enter(c) || exit_(c)) { fprintf(stderr, "initialisation failed\n"); return 4; }
    for (int k = 0; k < n; k++, t += hstep)
        if (step(c, t, hstep, 1)) { fprintf(stderr, "fmi2DoStep failed at step %d\n", k); return 4; }
    term(c);
    fr(c);
    printf("ok: %d steps\n", n);
    return 0;
}
