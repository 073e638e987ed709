/* The delay line of the workbench's discrete-time contract, in C: the one definition used
 * by the simulation loop (simulate.c, the "c" backend) and by the embedded controller
 * (wb_controller.c).
 *
 * Template of the suspension workbench (workbench/codegen/c/wb_delay_line.h). A ring of
 * `size` commands in storage the caller owns, ring[head] the oldest, and their running
 * sum: the plant receives in control period k the command of period k - d (zero before
 * any command), and the window integral of Eq. 6 is I_k = T_c * (u_{k-d} + ... + u_{k-1})
 * = T_c * in_flight. The sum is updated as in_flight += u - arriving, the same order of
 * operations as the Python and casadi backends. No allocation, no static state.
 *
 * The includer defines WB_DELAY_LINE_REAL (the floating-point type) before including.
 */
#ifndef WB_DELAY_LINE_H
#define WB_DELAY_LINE_H

#include <stddef.h>

#ifndef WB_DELAY_LINE_REAL
#define WB_DELAY_LINE_REAL double
#endif

typedef struct {
  WB_DELAY_LINE_REAL* ring;      /* size commands, owned by the caller */
  size_t size;                   /* d; 0: no delay (the command arrives at once) */
  size_t head;                   /* < size: the oldest */
  WB_DELAY_LINE_REAL in_flight;  /* running sum of the ring */
} wb_delay_line;

/* An empty line (every command in flight zero) over ring[0] ... ring[size - 1]. */
static inline void wb_delay_line_init(wb_delay_line* line, WB_DELAY_LINE_REAL* ring, size_t size) {
  size_t i;
  line->ring = ring;
  line->size = size;
  line->head = 0;
  line->in_flight = 0;
  for (i = 0; i < size; ++i) ring[i] = 0;
}

/* u_{k-d}: the command arriving in this period (0 without delay: a law cannot read its
 * own command). */
static inline WB_DELAY_LINE_REAL wb_delay_line_oldest(const wb_delay_line* line) {
  return line->size ? line->ring[line->head] : (WB_DELAY_LINE_REAL)0;
}

/* Stores this period's command and returns the one arriving now (without delay: the
 * command itself). */
static inline WB_DELAY_LINE_REAL wb_delay_line_exchange(wb_delay_line* line, WB_DELAY_LINE_REAL u) {
  WB_DELAY_LINE_REAL arriving;
  if (!line->size) return u;
  arriving = line->ring[line->head];
  line->ring[line->head] = u;
  line->head = line->head + 1 < line->size ? line->head + 1 : 0;
  line->in_flight += u - arriving;
  return arriving;
}

#endif
