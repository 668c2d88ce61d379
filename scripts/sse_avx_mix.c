/* Does this CPU charge for mixing legacy-SSE and VEX-256 instructions?
 *
 *   cc -O2 scripts/sse_avx_mix.c -o /tmp/sse_avx_mix && /tmp/sse_avx_mix
 *
 * Times two copies of a loop shaped like tract's AVX2 int8 kernel step (load 8 bytes, widen,
 * broadcast, multiply, add) with the YMM upper halves dirty: one loads with the legacy-SSE
 * `movq`, as tract-linalg 0.23.10's avx2_mmm_i32_8x8 did, one with the VEX `vmovq`
 * (vendor/tract-linalg/PATCHES.md). x86-64 with AVX2 only. */
#include <stdio.h>
#include <time.h>

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static unsigned char buf[64] __attribute__((aligned(64)));

#define LOOP(LOAD)                                                                              \
    __asm__ volatile("vpxor %%ymm0, %%ymm0, %%ymm0\n"                                            \
                     "vpcmpeqd %%ymm1, %%ymm1, %%ymm1\n" /* upper halves dirty */                 \
                     "mov %0, %%rcx\n"                                                           \
                     "1:\n" LOAD " (%1), %%xmm8\n"                                               \
                     "vpmovsxbw %%xmm8, %%ymm8\n"                                                \
                     "vpbroadcastb (%1), %%ymm9\n"                                               \
                     "vpmullw %%ymm8, %%ymm9, %%ymm9\n"                                          \
                     "vpaddw %%ymm9, %%ymm0, %%ymm0\n"                                           \
                     "dec %%rcx\n"                                                               \
                     "jnz 1b\n"                                                                  \
                     "vzeroupper\n" ::"r"(n),                                                    \
                     "r"(buf)                                                                    \
                     : "rcx", "xmm0", "xmm1", "xmm8", "xmm9", "memory")

int main(void) {
    const long n = 2000000;
    double best_sse = 1e9, best_vex = 1e9;
    for (int round = 0; round < 5; round++) {
        double t0 = now();
        LOOP("movq");
        double t1 = now();
        LOOP("vmovq");
        double t2 = now();
        if (t1 - t0 < best_sse) best_sse = t1 - t0;
        if (t2 - t1 < best_vex) best_vex = t2 - t1;
    }
    printf("legacy-SSE movq in a VEX-256 loop: %.2f ns per iteration\n", best_sse / n * 1e9);
    printf("VEX vmovq in the same loop:        %.2f ns per iteration\n", best_vex / n * 1e9);
    printf("ratio: %.0fx\n", best_sse / best_vex);
    return 0;
}
