/*
 * libcosim, a C++ co-simulation engine, as a native host of the FMU: this C program loads
 * libcosim's C library (libcosimc.so, shipped in the libcosimpy wheel), which loads the FMU
 * itself. It opens the valve with a held command pressure and prints the outputs.
 *
 *   cosim_host LIBCOSIMC.so FMU STEPS STEP_NS VR_P_COMMAND P_COMMAND VR_X VR_V VR_X_MAX
 *
 * Prints "x v x_max" with 17 digits, or "error <message>" (exit 1).
 */

#include <dlfcn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *(*create2_t)(int64_t, int64_t);
typedef void *(*slave_t)(const char *, const char *);
typedef int (*add_t)(void *, void *);
typedef int (*step_t)(void *, int64_t);
typedef void *(*create0_t)(void);
typedef int (*set_real_t)(void *, int, const uint32_t *, size_t, const double *);
typedef int (*get_real_t)(void *, int, const uint32_t *, size_t, double *);
typedef const char *(*message_t)(void);
typedef void (*level_t)(int);

static void *lib;
static void *sym(const char *name) {
    void *s = dlsym(lib, name);
    if (!s) {
        printf("error missing %s\n", name);
        exit(1);
    }
    return s;
}

int main(int argc, char **argv) {
    if (argc != 10) {
        fprintf(stderr, "usage: see the comment at the top of cosim_host.c\n");
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        printf("error %s\n", dlerror());
        return 1;
    }
    message_t last_error = (message_t)sym("cosim_last_error_message");
    ((level_t)sym("cosim_log_set_output_level"))(4); /* errors only */
    void *execution = ((create2_t)sym("cosim_execution_create"))(0, atoll(argv[4]));
    void *slave = ((slave_t)sym("cosim_local_slave_create"))(argv[2], "valve");
    if (!execution || !slave) {
        printf("error %s\n", last_error());
        return 1;
    }
    int index = ((add_t)sym("cosim_execution_add_slave"))(execution, slave);
    void *observer = ((create0_t)sym("cosim_last_value_observer_create"))();
    void *manipulator = ((create0_t)sym("cosim_override_manipulator_create"))();
    if (index < 0 || ((add_t)sym("cosim_execution_add_observer"))(execution, observer) ||
        ((add_t)sym("cosim_execution_add_manipulator"))(execution, manipulator)) {
        printf("error %s\n", last_error());
        return 1;
    }
    uint32_t command = (uint32_t)atoi(argv[5]);
    double pressure = atof(argv[6]);
    if (((set_real_t)sym("cosim_manipulator_slave_set_real"))(manipulator, index, &command, 1,
                                                             &pressure) ||
        ((step_t)sym("cosim_execution_step"))(execution, atoll(argv[3]))) {
        printf("error %s\n", last_error());
        return 1;
    }
    uint32_t outputs[3] = {(uint32_t)atoi(argv[7]), (uint32_t)atoi(argv[8]),
                           (uint32_t)atoi(argv[9])};
    double values[3];
    if (((get_real_t)sym("cosim_observer_slave_get_real"))(observer, index, outputs, 3, values)) {
        printf("error %s\n", last_error());
        return 1;
    }
    printf("%.17g %.17g %.17g\n", values[0], values[1], values[2]);
    return 0;
}
