/* Runs the package's test vectors (suspension workbench template,
 * workbench/codegen/c/vectors_main.c).
 *   make vectors        on this machine: prints steps, failed, first_failure, worst and
 *                       exits with status 0 when every step passes
 *   make vectors-qemu   for a Cortex-M4F, run under qemu-arm (user mode): no C library,
 *                       the exit status is the number of failed steps (at most 255), 0
 *                       when every step passes
 */
${FP_PRAGMAS}
#include "wb_vectors.h"

static wb_ctrl_real vectors_ring[WB_RING_SIZE];

#ifdef VECTORS_BARE_METAL
/* qemu-arm's Linux user mode: the exit system call, nothing else */
void vectors_start(void) __attribute__((noreturn));
static void vectors_exit(int code) __attribute__((noreturn));
static void vectors_exit(int code) {
  register int r0 __asm__("r0") = code;
  register int r7 __asm__("r7") = 1;
  __asm__ volatile("svc 0" : : "r"(r0), "r"(r7));
  for (;;) {}
}
void vectors_start(void) {
  const long failed = wb_vectors_run(vectors_ring, WB_RING_SIZE, 0, 0);
  vectors_exit(failed < 0 ? 255 : (failed > 254 ? 254 : (int)failed));
}
#else
#include <stdio.h>
int main(void) {
  long first = -1;
  wb_ctrl_real worst = 0;
  const long failed = wb_vectors_run(vectors_ring, WB_RING_SIZE, &first, &worst);
  printf("steps=%ld\nfailed=%ld\nfirst_failure=%ld\nworst=%.9g\n", (long)WB_VECTOR_STEPS,
         failed, first, (double)worst);
  return failed == 0 ? 0 : 1;
}
#endif
