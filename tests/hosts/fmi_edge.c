/* fmi_edge: hostile FMI 2.0 co-simulation calls from a native host (no Python of its own).
 *
 *   fmi_edge CASE UNZIPDIR MODEL_IDENTIFIER
 *
 * Prints "key value" lines: the status of each call (0 OK .. 4 Fatal), 1/0 for a pointer
 * that is NULL, and at the end "done 1" after a valid instance of the FMU was initialized,
 * stepped, terminated and freed in the same process (on its default parameters).  A crash is
 * a signal exit status.
 *
 * CASE: freestate (fmi2FreeFMUstate clears the pointer, accepts a NULL state and a NULL
 * argument), deserialize (bytes that are not a state, 0 bytes; the instance steps on),
 * deserialize_free (bytes that are not a state, then only fmi2FreeInstance), location
 * (fmi2Instantiate with a NULL, empty, non-file and missing resource location).
 *
 * Build: cc -std=c99 -Wall -Wextra -pedantic -I<FMI 2 headers> fmi_edge.c -ldl
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)category;
    fprintf(stderr, "[%s %d] %s\n", name ? name : "?", (int)status, message ? message : "");
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2DoStepTYPE *step;
    fmi2TerminateTYPE *terminate;
    fmi2GetFMUstateTYPE *get_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2DeSerializeFMUstateTYPE *deserialize;
} Api;

/* dlsym into a function pointer without a cast between object and function pointers */
static int load(void *lib, const char *name, void *function_pointer)
{
    void *symbol = dlsym(lib, name);
    if (!symbol) {
        fprintf(stderr, "missing %s\n", name);
        return -1;
    }
    memcpy(function_pointer, &symbol, sizeof symbol);
    return 0;
}

static fmi2Component initialized(const Api *api, const char *uri)
{
    fmi2Component c = api->instantiate("edge", fmi2CoSimulation, "", uri, &callbacks, fmi2False,
                                       fmi2True);
    if (!c) return NULL;
    printf("setup %d\n", (int)api->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    printf("enter %d\n", (int)api->enter(c));
    printf("exit %d\n", (int)api->exit_init(c));
    printf("step %d\n", (int)api->step(c, 0.0, 0.01, fmi2True));
    return c;
}

static int run_case(const Api *api, const char *kase, const char *uri)
{
    static const char junk[] = "these bytes are not a serialized FMU state";
    if (strcmp(kase, "location") == 0) {
        const char *bad[] = {NULL, "", "http://example.invalid/resources",
                             "file:///nonexistent/resources"};
        const char *key[] = {"null", "empty", "http", "missing"};
        for (int i = 0; i < 4; i++) {
            fmi2Component c = api->instantiate("bad", fmi2CoSimulation, "", bad[i], &callbacks,
                                               fmi2False, fmi2True);
            printf("location_%s_null %d\n", key[i], c == NULL);
            if (c) api->free_instance(c);
        }
        return 0;
    }
    fmi2Component c = initialized(api, uri);
    if (!c) return 1;
    if (strcmp(kase, "freestate") == 0) {
        fmi2FMUstate s = NULL;
        printf("get_state %d\n", (int)api->get_state(c, &s));
        printf("state_null %d\n", s == NULL);
        printf("free_state %d\n", (int)api->free_state(c, &s));
        printf("freed_null %d\n", s == NULL);
        printf("free_null_state %d\n", (int)api->free_state(c, &s));
        printf("free_null_argument %d\n", (int)api->free_state(c, NULL));
    } else if (strcmp(kase, "deserialize") == 0 || strcmp(kase, "deserialize_free") == 0) {
        fmi2FMUstate s = NULL;
        printf("deserialize_junk %d\n",
               (int)api->deserialize(c, (const fmi2Byte *)junk, sizeof junk, &s));
        printf("junk_state_null %d\n", s == NULL);
        if (strcmp(kase, "deserialize_free") == 0) {
            api->free_instance(c);  /* nothing else after the failed call */
            return 0;
        }
        printf("deserialize_empty %d\n", (int)api->deserialize(c, (const fmi2Byte *)"", 0, &s));
        printf("step_after %d\n", (int)api->step(c, 0.01, 0.01, fmi2True));
    } else {
        fprintf(stderr, "unknown case %s\n", kase);
        return 2;
    }
    printf("terminate %d\n", (int)api->terminate(c));
    api->free_instance(c);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: fmi_edge CASE UNZIPDIR MODEL_IDENTIFIER\n");
        return 2;
    }
    setvbuf(stdout, NULL, _IOLBF, 0);  /* every line out before a crash */
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[2], argv[3]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[2]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 2;
    }
    Api api;
    if (load(lib, "fmi2Instantiate", &api.instantiate) ||
        load(lib, "fmi2FreeInstance", &api.free_instance) ||
        load(lib, "fmi2SetupExperiment", &api.setup) ||
        load(lib, "fmi2EnterInitializationMode", &api.enter) ||
        load(lib, "fmi2ExitInitializationMode", &api.exit_init) ||
        load(lib, "fmi2DoStep", &api.step) || load(lib, "fmi2Terminate", &api.terminate) ||
        load(lib, "fmi2GetFMUstate", &api.get_state) ||
        load(lib, "fmi2FreeFMUstate", &api.free_state) ||
        load(lib, "fmi2DeSerializeFMUstate", &api.deserialize))
        return 2;
    const int status = run_case(&api, argv[1], uri);
    if (status != 0) return status;
    /* the process, and the interpreter of a Python FMU, are intact */
    fmi2Component c = initialized(&api, uri);
    if (!c) return 1;
    printf("done_terminate %d\n", (int)api.terminate(c));
    api.free_instance(c);
    printf("done 1\n");
    return 0;
}
