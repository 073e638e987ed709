/* The package's software-in-the-loop test vectors (suspension workbench template,
 * workbench/codegen/c/wb_vectors.h; the data, generated from the double-precision python
 * reference, is in wb_vectors.c).
 * Run: ${VECTOR_RUN}
 * Limits: ${VECTOR_LIMITS}
 * Tolerance of step k: u_round * (n + k) * (|u_k| + max|u|), the first-order rounding
 * bound of the package's arithmetic (u_round of its precision, n = ${VECTOR_OPERATIONS}
 * operations of the law). */
#ifndef WB_VECTORS_H
#define WB_VECTORS_H

#include <stddef.h>

#include "wb_controller.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The symbol carries the precision and the configuration id, as the controller's. */
#define wb_vectors_run wb_vectors_run_${SYMBOL}

#define WB_VECTOR_STEPS ${VECTOR_STEPS}L /* control periods */
#define WB_VECTOR_RATED ${VECTOR_RATED}  /* 1: default limits, every status must be 0 */

/* Steps a controller initialised here (storage: ring, at least WB_RING_SIZE elements)
 * through the vectors. Returns the number of failed steps (a command farther from the
 * expected one than its tolerance, a negative status, or with WB_VECTOR_RATED a status
 * other than 0), or -1 when the controller cannot be initialised; *first_failure (may be
 * NULL) receives the first failed step (-1: none), *worst (may be NULL) the largest
 * |u - expected| / tolerance (below 1: every step passed). */
long wb_vectors_run(wb_ctrl_real* ring, size_t ring_length, long* first_failure,
                    wb_ctrl_real* worst);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* WB_VECTORS_H */
