/* The package's software-in-the-loop test vectors, run on any target (suspension
 * workbench template, workbench/codegen/c/wb_vectors.c): the controller is stepped
 * through wb_vectors.h's inputs and every command compared with the double-precision
 * python reference within its tolerance. Plain C99 in the package's precision: nothing in
 * double, no C library call, no static state (call it from the supplier's own harness on
 * the target, or through vectors_main.c). */
${FP_PRAGMAS}
#include "wb_vectors.h"

#include <float.h>
#include <math.h>

#if ${IS_FLOAT}
#define WB_VECTOR_NO_LIMIT FLT_MAX
#define WB_VECTOR_FABS fabsf
#else
#define WB_VECTOR_NO_LIMIT DBL_MAX
#define WB_VECTOR_FABS fabs
#endif

${VECTOR_DATA}

long wb_vectors_run(wb_ctrl_real* ring, size_t ring_length, long* first_failure,
                    wb_ctrl_real* worst) {
  wb_controller c;
  wb_controller_limits limits = wb_controller_default_limits();
  wb_ctrl_real u = 0.0;
  wb_ctrl_real largest = 0.0;
  long k;
  long failed = 0;
  long first = -1;
  int status;
#if !WB_VECTOR_RATED
  /* the reference exceeds the rating (its actuator is ideal): limits that never bind */
  limits.u_min = -WB_VECTOR_NO_LIMIT;
  limits.u_max = WB_VECTOR_NO_LIMIT;
  limits.rate_max = WB_VECTOR_NO_LIMIT;
#endif
  if (wb_controller_init(&c, ring, ring_length, &limits) != WB_OK) {
    failed = -1;
  } else {
    for (k = 0; k < WB_VECTOR_STEPS; ++k) {
      wb_ctrl_real gap;
      wb_ctrl_real ratio;
      int i;
      int signal_failed = 0;
      status = wb_controller_step(&c, wb_vector_x[k], wb_vector_ref[k], &u, NULL);
      gap = WB_VECTOR_FABS(u - wb_vector_u[k]);
      ratio = gap / wb_vector_tolerance[k];
      if (ratio > largest) {
        largest = ratio;
      }
      /* the law's signals (its memory's course shows in them) */
      for (i = 0; i < WB_NS; ++i) {
        const wb_ctrl_real off = WB_VECTOR_FABS(c.signals[i] - wb_vector_signals[k][i]);
        const wb_ctrl_real part = off / wb_vector_signal_tolerance[k][i];
        if (part > largest) {
          largest = part;
        }
        if (!(off <= wb_vector_signal_tolerance[k][i])) {
          signal_failed = 1;
        }
      }
      /* written so that a NaN fails */
      if (!(gap <= wb_vector_tolerance[k]) || (signal_failed != 0) || (status < 0)
          || ((WB_VECTOR_RATED != 0) && (status != 0))) {
        if (first < 0) {
          first = k;
        }
        ++failed;
      }
    }
  }
  if (first_failure != NULL) {
    *first_failure = first;
  }
  if (worst != NULL) {
    *worst = largest;
  }
  return failed;
}
