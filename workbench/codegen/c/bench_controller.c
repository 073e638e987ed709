/* Benchmark of wb_controller_step inside a C loop (suspension workbench template).
 * Prints ns_per_call; the inputs vary every call so that nothing is hoisted. Works for
 * any generated controller (WB_NX states). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>

#include "wb_controller.h"

/* The delay line's storage belongs to the application (static: any allowed size fits). */
static wb_ctrl_real ring[WB_RING_SIZE];

int main(void) {
  const long calls = ${CALLS};
  wb_controller c;
  wb_ctrl_real x[WB_NX], ref[3] = {0, 0, 0}, u = 0, sink = 0;
  struct timespec t0, t1;
  long k;
  int i, failed = 0;
  for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(1e-3 * (i + 1));
  const wb_controller_limits limits = wb_controller_default_limits();
  if (wb_controller_init(&c, ring, WB_RING_SIZE, &limits) != WB_OK) return 1;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (k = 0; k < calls; ++k) {
    /* Small states that change every call (two of them; the others stay put). */
    x[0] = (wb_ctrl_real)(1e-3 * (double)(k & 1023) / 1024.0);
    x[WB_NX - 1] = (wb_ctrl_real)(1e-2 * (double)((k >> 3) & 255) / 256.0);
    failed += wb_controller_step(&c, x, ref, &u, NULL) < 0;
    sink += u;
  }
  clock_gettime(CLOCK_MONOTONIC, &t1);
  printf("ns_per_call=%.6g\n",
         ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec))
         / (double)calls);
  printf("checksum=%.6g\n", (double)sink);
  printf("failed=%d\n", failed);
  return 0;
}
