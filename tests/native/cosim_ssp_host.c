/*
 * libcosim, a C++ co-simulation engine, loading an SSP: this C program loads libcosim's C
 * library (libcosimc.so, shipped in the libcosimpy wheel), which reads the .ssp archive
 * (SystemStructure.ssd and the FMUs in it), connects the FMUs as it says and steps them at a
 * fixed step. No Python in this process until the FMUs' own fronts load it.
 *
 *   cosim_ssp_host LIBCOSIMC.so SSP STEPS STEP_NS SLAVE:VR [SLAVE:VR ...]
 *
 * Prints one line per step, "time value...", the values (17 digits) of the Real variables
 * named (slave name, value reference) after the step; or "error <message>" (exit 1).
 */

#include <dlfcn.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define SLAVE_NAME_MAX_SIZE 1024 /* libcosimc's cosim_slave_info */
typedef struct {
    char name[SLAVE_NAME_MAX_SIZE];
    int index;
} slave_info;

typedef void *(*ssp_create_t)(const char *, bool, int64_t, int64_t);
typedef size_t (*count_t)(void *);
typedef int (*infos_t)(void *, slave_info *, size_t);
typedef int (*add_t)(void *, void *);
typedef int (*step_t)(void *, int64_t);
typedef void *(*create0_t)(void);
typedef int (*get_real_t)(void *, int, const uint32_t *, size_t, double *);
typedef const char *(*message_t)(void);
typedef void (*level_t)(int);

static void *lib;
static message_t last_error;
static void *sym(const char *name) {
    void *s = dlsym(lib, name);
    if (!s) {
        printf("error missing %s\n", name);
        exit(1);
    }
    return s;
}
static void fail(void) {
    printf("error %s\n", last_error());
    exit(1);
}

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: see the comment at the top of cosim_ssp_host.c\n");
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        printf("error %s\n", dlerror());
        return 1;
    }
    last_error = (message_t)sym("cosim_last_error_message");
    ((level_t)sym("cosim_log_set_output_level"))(4); /* errors only */
    long long steps = atoll(argv[3]);
    int64_t step_ns = atoll(argv[4]);
    void *execution =
        ((ssp_create_t)sym("cosim_ssp_fixed_step_execution_create"))(argv[2], false, 0, step_ns);
    if (!execution) fail();
    size_t n = ((count_t)sym("cosim_execution_get_num_slaves"))(execution);
    slave_info *infos = calloc(n, sizeof *infos);
    if (!infos || ((infos_t)sym("cosim_execution_get_slave_infos"))(execution, infos, n)) fail();

    int nvars = argc - 5;
    int *slaves = calloc((size_t)nvars, sizeof *slaves);
    uint32_t *vrs = calloc((size_t)nvars, sizeof *vrs);
    for (int i = 0; i < nvars; i++) {
        char *arg = argv[5 + i], *colon = strchr(arg, ':');
        if (!colon) {
            printf("error %s is not SLAVE:VR\n", arg);
            return 1;
        }
        *colon = '\0';
        slaves[i] = -1;
        for (size_t j = 0; j < n; j++)
            if (strcmp(infos[j].name, arg) == 0) slaves[i] = infos[j].index;
        if (slaves[i] < 0) {
            printf("error no slave named %s in the SSP\n", arg);
            return 1;
        }
        vrs[i] = (uint32_t)strtoul(colon + 1, NULL, 10);
    }
    void *observer = ((create0_t)sym("cosim_last_value_observer_create"))();
    if (((add_t)sym("cosim_execution_add_observer"))(execution, observer)) fail();
    step_t step = (step_t)sym("cosim_execution_step");
    get_real_t get_real = (get_real_t)sym("cosim_observer_slave_get_real");
    for (long long k = 1; k <= steps; k++) {
        if (step(execution, 1)) fail();
        printf("%.17g", (double)(k * step_ns) * 1e-9);
        for (int i = 0; i < nvars; i++) {
            double value;
            if (get_real(observer, slaves[i], &vrs[i], 1, &value)) fail();
            printf(" %.17g", value);
        }
        printf("\n");
    }
    free(infos);
    free(slaves);
    free(vrs);
    return 0;
}
