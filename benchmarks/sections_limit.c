/* The memory pattern of the control step's sections alone, in C: what this machine gives.
 *
 *   gcc -O3 -march=native -funroll-all-loops benchmarks/sections_limit.c -o /tmp/sections_limit
 *   /tmp/sections_limit 0     # 3 loads (c, r, state), 1 store, 2 FMAs a section
 *   /tmp/sections_limit 1     # the same without the store
 *
 * 99 sections (FOPTID: 3 joints x 3 channels x 11) of 8 lanes (one 512-bit vector each), the
 * nine sum chains interleaved as in fo_controllers.laws._fast_ir, coefficients and states in
 * L1.  Prints ns per step and cycles per section (at the clock given as the second argument,
 * GHz, default 3.29: this VM's, from the 4-cycle latency of a dependent vfmadd chain).
 * Needs AVX-512F. */
#include <immintrin.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#define NSEC 99
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + t.tv_nsec * 1e-9; }
int main(int argc, char **argv) {
    int mode = argc > 1 ? atoi(argv[1]) : 0;
    double ghz = argc > 2 ? atof(argv[2]) : 3.29;
    double *c = aligned_alloc(64, 2 * NSEC * 64), *s = aligned_alloc(64, NSEC * 64);
    for (int i = 0; i < 2 * NSEC * 8; i++) c[i] = 0.5 + 1e-3 * (i % 7);
    for (int i = 0; i < NSEC * 8; i++) s[i] = 0;
    __m512d x[9], y[9];
    for (int i = 0; i < 9; i++) { x[i] = _mm512_set1_pd(1e-3 * (i + 1)); y[i] = _mm512_setzero_pd(); }
    long steps = 2000000;
    double t0 = now();
    for (long t = 0; t < steps; t++) {
        for (int k = 0; k < 11; k++)
            for (int ch = 0; ch < 9; ch++) {
                int sec = ch * 11 + k;
                __m512d cc = _mm512_load_pd(c + 16 * sec), rr = _mm512_load_pd(c + 16 * sec + 8);
                __m512d v = _mm512_fmadd_pd(cc, _mm512_load_pd(s + 8 * sec), x[ch]);
                if (mode != 1) _mm512_store_pd(s + 8 * sec, v);
                y[ch] = _mm512_fmadd_pd(rr, v, y[ch]);
            }
        for (int i = 0; i < 9; i++) y[i] = _mm512_mul_pd(y[i], _mm512_set1_pd(1e-3));   /* no denormals */
    }
    double t1 = now(), tot = 0;
    for (int i = 0; i < 9; i++) tot += _mm512_reduce_add_pd(y[i]);
    printf("mode %d: %.1f ns per step, %.2f cycles per section at %.2f GHz (checksum %g)\n", mode,
           (t1 - t0) / steps * 1e9, (t1 - t0) / steps * ghz * 1e9 / NSEC, ghz, tot + s[3]);
    return 0;
}
