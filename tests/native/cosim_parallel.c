/*
 * libcosim (its C library, libcosimc.so from the libcosimpy wheel) stepping several valve
 * instances of different orifices, for the tests and benchmarks/threads.py. libcosim's
 * fixed-step algorithm steps the slaves of an execution from its worker threads.
 *
 *   cosim_parallel LIBCOSIMC.so FMU STEPS STEP_NS ROUNDS VR_D_ORIFICE VR_X VR_V VR_X_MAX D...
 *
 * The command pressure is left to the FMU (its reference history). Every round runs the
 * same work twice: one execution per orifice, one after the other ("sequential"), and one
 * execution with all of them ("together"); only cosim_execution_step is timed. Prints per
 * round "round K sequential S together S", then "best sequential S together S ratio R",
 * "threads N" (the process's threads while the execution runs) and per orifice
 * "orifice D sequential X V X_MAX together X V X_MAX" (hexadecimal floats: bit-exact).
 */

#define _GNU_SOURCE
#include <dirent.h>
#include <dlfcn.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

typedef void *(*create2_t)(int64_t, int64_t);
typedef void *(*slave_t)(const char *, const char *);
typedef int (*add_t)(void *, void *);
typedef int (*step_t)(void *, int64_t);
typedef void *(*create0_t)(void);
typedef int (*initial_t)(void *, int, uint32_t, double);
typedef int (*get_real_t)(void *, int, const uint32_t *, size_t, double *);
typedef const char *(*message_t)(void);
typedef void (*level_t)(int);
typedef int (*destroy_t)(void *);

static void *lib;
static void *sym(const char *name) {
    void *s = dlsym(lib, name);
    if (!s) {
        printf("error missing %s\n", name);
        exit(1);
    }
    return s;
}

static double seconds(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int count_threads(void) {
    DIR *dir = opendir("/proc/self/task");
    int n = 0;
    for (struct dirent *e; dir && (e = readdir(dir)) != NULL;) n += e->d_name[0] != '.';
    if (dir) closedir(dir);
    return n;
}

static const char *fmu;
static long long steps, step_ns;
static uint32_t vr_orifice, outputs[3];
static int threads_seen;

static void fail(void) {
    printf("error %s\n", ((message_t)sym("cosim_last_error_message"))());
    exit(1);
}

/* One execution with the orifices d[0..n-1]; stores x, v, x_max per slave in out; returns
 * the seconds spent in cosim_execution_step. */
static double run(const double *d, int n, double *out) {
    void *execution = ((create2_t)sym("cosim_execution_create"))(0, step_ns);
    void *observer = ((create0_t)sym("cosim_last_value_observer_create"))();
    if (!execution || !observer || ((add_t)sym("cosim_execution_add_observer"))(execution,
                                                                              observer))
        fail();
    int index[64];
    for (int i = 0; i < n; i++) {
        char name[32];
        snprintf(name, sizeof name, "valve%d", i);
        void *slave = ((slave_t)sym("cosim_local_slave_create"))(fmu, name);
        add_t add = (add_t)sym("cosim_execution_add_slave");
        if (!slave || (index[i] = add(execution, slave)) < 0 ||
            ((initial_t)sym("cosim_execution_set_real_initial_value"))(execution, index[i],
                                                                       vr_orifice, d[i]))
            fail();
    }
    double started = seconds();
    if (((step_t)sym("cosim_execution_step"))(execution, steps)) fail();
    double spent = seconds() - started;
    int now = count_threads();
    if (now > threads_seen) threads_seen = now;
    for (int i = 0; i < n; i++)
        if (((get_real_t)sym("cosim_observer_slave_get_real"))(observer, index[i], outputs, 3,
                                                               out + 3 * i))
            fail();
    ((destroy_t)sym("cosim_execution_destroy"))(execution);
    ((destroy_t)sym("cosim_observer_destroy"))(observer);
    return spent;
}

int main(int argc, char **argv) {
    if (argc < 11) {
        fprintf(stderr, "usage: see the comment at the top of cosim_parallel.c\n");
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        printf("error %s\n", dlerror());
        return 1;
    }
    ((level_t)sym("cosim_log_set_output_level"))(4); /* errors only */
    fmu = argv[2];
    steps = atoll(argv[3]);
    step_ns = atoll(argv[4]);
    int rounds = atoi(argv[5]);
    vr_orifice = (uint32_t)atol(argv[6]);
    for (int i = 0; i < 3; i++) outputs[i] = (uint32_t)atol(argv[7 + i]);
    int n = argc - 10;
    if (n > 64) return 2;
    double d[64], alone[3 * 64], together[3 * 64], best[2] = {INFINITY, INFINITY};
    for (int i = 0; i < n; i++) d[i] = atof(argv[10 + i]);
    for (int round = 0; round < rounds; round++) {
        double sequential = 0.0;
        for (int i = 0; i < n; i++) sequential += run(d + i, 1, alone + 3 * i);
        double all = run(d, n, together);
        printf("round %d sequential %.6f together %.6f\n", round, sequential, all);
        if (sequential < best[0]) best[0] = sequential;
        if (all < best[1]) best[1] = all;
    }
    printf("best sequential %.6f together %.6f ratio %.4f\n", best[0], best[1], best[1] / best[0]);
    printf("threads %d\n", threads_seen);
    for (int i = 0; i < n; i++)
        printf("orifice %g sequential %a %a %a together %a %a %a\n", d[i], alone[3 * i],
               alone[3 * i + 1], alone[3 * i + 2], together[3 * i], together[3 * i + 1],
               together[3 * i + 2]);
    return 0;
}
