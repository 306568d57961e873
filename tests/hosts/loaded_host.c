/* loaded_host.c: the closed loop of closed_loop.h with both native FMUs loaded from their
 * shared libraries, as an FMI importer loads them: LoadLibrary/GetProcAddress on Windows,
 * dlopen/dlsym elsewhere (the loader layer below is all that differs).
 *
 *   loaded_host PLANT_LIBRARY CONTROLLER_LIBRARY
 *
 * Output: that of closed_loop (closed_loop.h); exit status 2 if a library or a function is
 * missing.
 *
 * Build (tests/test_cross_platform_hosts.py): this file and closed_loop.c, C99 warning-free,
 * with -I<FMI 2 headers> -I<dir of hil_variables.h>; -ldl where dlopen needs it (glibc before
 * 2.34), e.g. zig cc -target x86_64-windows-gnu or -target aarch64-linux-gnu.2.17.
 */
#if !defined(_WIN32)
#define _POSIX_C_SOURCE 200809L
#endif
#include <stdio.h>
#include <string.h>

#include "closed_loop.h"

/* --- the loader layer: open a library, find a symbol ------------------------------------ */
#if defined(_WIN32)
#include <windows.h>

typedef HMODULE Library;

static Library open_library(const char *path)
{
    Library lib = LoadLibraryA(path);
    if (!lib) fprintf(stderr, "LoadLibrary %s: error %lu\n", path, (unsigned long)GetLastError());
    return lib;
}

/* GetProcAddress into a function pointer without a cast between incompatible pointers */
static int find_symbol(Library lib, const char *name, void *function_pointer)
{
    FARPROC symbol = GetProcAddress(lib, name);
    if (!symbol) return -1;
    memcpy(function_pointer, &symbol, sizeof symbol);
    return 0;
}
#else
#include <dlfcn.h>

typedef void *Library;

static Library open_library(const char *path)
{
    Library lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) fprintf(stderr, "dlopen: %s\n", dlerror());
    return lib;
}

/* dlsym into a function pointer without a cast between object and function pointers */
static int find_symbol(Library lib, const char *name, void *function_pointer)
{
    void *symbol = dlsym(lib, name);
    if (!symbol) return -1;
    memcpy(function_pointer, &symbol, sizeof symbol);
    return 0;
}
#endif

/* --------------------------------------------------------------------------------------- */

static int load(Library lib, const char *name, void *function_pointer)
{
    if (find_symbol(lib, name, function_pointer) != 0) {
        fprintf(stderr, "missing %s\n", name);
        return -1;
    }
    return 0;
}

static int load_fmu(const char *path, FmuFunctions *f)
{
    Library lib = open_library(path);
    if (!lib) return -1;
    return load(lib, "fmi2Instantiate", &f->instantiate) ||
           load(lib, "fmi2FreeInstance", &f->free_instance) ||
           load(lib, "fmi2SetupExperiment", &f->setup_experiment) ||
           load(lib, "fmi2EnterInitializationMode", &f->enter_initialization) ||
           load(lib, "fmi2ExitInitializationMode", &f->exit_initialization) ||
           load(lib, "fmi2Terminate", &f->terminate) || load(lib, "fmi2GetReal", &f->get_real) ||
           load(lib, "fmi2SetReal", &f->set_real) ||
           load(lib, "fmi2GetBoolean", &f->get_boolean) ||
           load(lib, "fmi2SetInteger", &f->set_integer) || load(lib, "fmi2DoStep", &f->do_step)
               ? -1
               : 0;
}

int main(int argc, char **argv)
{
    FmuFunctions plant, controller;
    if (argc != 3) {
        fprintf(stderr, "usage: loaded_host PLANT_LIBRARY CONTROLLER_LIBRARY\n");
        return 2;
    }
    if (load_fmu(argv[1], &plant) != 0 || load_fmu(argv[2], &controller) != 0) return 2;
    return closed_loop(&plant, &controller);
}
