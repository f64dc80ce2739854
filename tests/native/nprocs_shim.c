/*
 * Preloaded into a host process (LD_PRELOAD), makes get_nprocs() answer $FAKE_NPROCS
 * (default 4): libstdc++'s std::thread::hardware_concurrency() asks it, and libcosim's
 * fixed-step algorithm starts hardware_concurrency() - 1 worker threads. So libcosim runs
 * with several workers on a 2-core machine too (tests/test_native_host.py,
 * benchmarks/threads.py).
 */

#include <stdlib.h>

int get_nprocs(void) {
    const char *n = getenv("FAKE_NPROCS");
    return n ? atoi(n) : 4;
}

int get_nprocs_conf(void) { return get_nprocs(); }
