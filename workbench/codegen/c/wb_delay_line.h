/* The delay line of the workbench's discrete-time contract, in C: the one definition used
 * by the simulation loop (simulate.c, the "c" backend) and by the embedded controller
 * (wb_controller.c).
 *
 * Template of the suspension workbench (workbench/codegen/c/wb_delay_line.h). A ring of
 * `size` commands in storage the caller owns, ring[head] the oldest, and their running
 * sum: the plant receives in control period k the command of period k - d (zero before
 * any command), and the window integral of Eq. 6 is I_k = T_c * (u_{k-d} + ... + u_{k-1})
 * = T_c * in_flight. wb_delay_line_exchange updates the sum as in_flight += u - arriving,
 * the same order of operations as the Python and casadi backends (the simulation loops).
 * wb_delay_line_exchange_compensated (the embedded controller) keeps it compensated
 * (Kahan) and replaces it, once per revolution of the ring, by the sum of the commands
 * stored during that revolution, which is then exactly the ring's content: it cannot drift,
 * and a non-finite command that entered the ring leaves the sum once it left the ring.
 * No allocation, no static state.
 *
 * The includer defines WB_DELAY_LINE_REAL (the floating-point type) before including.
 * The controller package's copy has it fixed to its wb_ctrl_real instead
 * (workbench.codegen.package.packaged_delay_line).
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
  /* Compensated form only (wb_delay_line_exchange_compensated): the rounding error of
   * in_flight, and the sum of the commands stored since head was last 0 with its error. */
  WB_DELAY_LINE_REAL in_flight_error;
  WB_DELAY_LINE_REAL revolution;
  WB_DELAY_LINE_REAL revolution_error;
} wb_delay_line;

/* An empty line (every command in flight zero) over ring[0] ... ring[size - 1]. */
static inline void wb_delay_line_init(wb_delay_line* line, WB_DELAY_LINE_REAL* ring, size_t size) {
  size_t i;
  line->ring = ring;
  line->size = size;
  line->head = 0u;
  line->in_flight = 0.0;
  line->in_flight_error = 0.0;
  line->revolution = 0.0;
  line->revolution_error = 0.0;
  for (i = 0u; i < size; ++i) {
    ring[i] = 0.0;
  }
}

/* 1 if the line can be used: storage given (or no delay) and head inside the ring. */
static inline int wb_delay_line_valid(const wb_delay_line* line) {
  return (line->size == 0u) || ((line->ring != NULL) && (line->head < line->size));
}

/* Every command in flight = value (a warm start: the actuator already holds a force);
 * head 0, the sum that of the ring. */
static inline void wb_delay_line_fill(wb_delay_line* line, WB_DELAY_LINE_REAL value) {
  size_t i;
  line->head = 0u;
  line->in_flight = 0.0;
  line->in_flight_error = 0.0;
  line->revolution = 0.0;
  line->revolution_error = 0.0;
  for (i = 0u; i < line->size; ++i) {
    const WB_DELAY_LINE_REAL y = value - line->in_flight_error;
    const WB_DELAY_LINE_REAL t = line->in_flight + y;
    line->in_flight_error = (t - line->in_flight) - y;
    line->in_flight = t;
    line->ring[i] = value;
  }
}

/* u_{k-d}: the command arriving in this period (0 without delay: a law cannot read its
 * own command). */
static inline WB_DELAY_LINE_REAL wb_delay_line_oldest(const wb_delay_line* line) {
  WB_DELAY_LINE_REAL arriving = 0.0; /* (in the real type: no double arithmetic) */
  if (line->size != 0u) {
    arriving = line->ring[line->head];
  }
  return arriving;
}

/* Stores this period's command and returns the one arriving now (without delay: the
 * command itself). */
static inline WB_DELAY_LINE_REAL wb_delay_line_exchange(wb_delay_line* line, WB_DELAY_LINE_REAL u) {
  WB_DELAY_LINE_REAL arriving;
  if (line->size == 0u) {
    return u;
  }
  arriving = line->ring[line->head];
  line->ring[line->head] = u;
  line->head = ((line->head + 1u) < line->size) ? (line->head + 1u) : 0u;
  line->in_flight += u - arriving;
  return arriving;
}

/* sum += value, compensated (Kahan): error holds what the sum lost to rounding, negated.
 * Needs IEEE arithmetic as written (no -ffast-math: it would drop the compensation). */
static inline void wb_delay_line_add(WB_DELAY_LINE_REAL* sum, WB_DELAY_LINE_REAL* error,
                                     WB_DELAY_LINE_REAL value) {
  const WB_DELAY_LINE_REAL y = value - *error;
  const WB_DELAY_LINE_REAL t = *sum + y;
  *error = (t - *sum) - y;
  *sum = t;
}

/* wb_delay_line_exchange with the sum kept compensated and re-summed once per revolution
 * (see the top of this file). The caller checks wb_delay_line_valid first. */
static inline WB_DELAY_LINE_REAL wb_delay_line_exchange_compensated(wb_delay_line* line,
                                                                    WB_DELAY_LINE_REAL u) {
  WB_DELAY_LINE_REAL arriving;
  if (line->size == 0u) {
    return u;
  }
  arriving = line->ring[line->head];
  line->ring[line->head] = u;
  wb_delay_line_add(&line->in_flight, &line->in_flight_error, u);
  wb_delay_line_add(&line->in_flight, &line->in_flight_error, -arriving);
  wb_delay_line_add(&line->revolution, &line->revolution_error, u);
  if ((line->head + 1u) < line->size) {
    line->head = line->head + 1u;
  } else { /* a revolution: the ring holds exactly the commands summed since head was 0 */
    line->head = 0u;
    line->in_flight = line->revolution;
    line->in_flight_error = line->revolution_error;
    line->revolution = 0.0;
    line->revolution_error = 0.0;
  }
  return arriving;
}

/* (Not in a controller package's copy, packaged_delay_line: from here to the end.)
 * The same delay line for `lanes` runs side by side (the batched loop, simulate_lanes.c):
 * lane j has its own delay d[j] <= rows, its commands in ring[slot * lanes + j] (rows
 * slots of lanes, zero at the start) and its running sum in_flight[j]; the head, the slot
 * this period's commands go to, is common. Lane j's command of period k - d[j] is in slot
 * (head - d[j]) mod rows: written d[j] periods ago, and not overwritten since (rows >=
 * d[j]), or never written (zero) before period d[j]. Per lane exactly the contract of
 * wb_delay_line_oldest and wb_delay_line_exchange (the same operations), as loops over the
 * lanes the compiler vectorises. */
static inline void wb_delay_lines_oldest(long lanes, long rows, long head, const int* d,
                                         const WB_DELAY_LINE_REAL* ring,
                                         WB_DELAY_LINE_REAL* arriving) {
  long j;
  for (j = 0; j < lanes; ++j) {
    const long slot = head - d[j] < 0 ? head - d[j] + rows : head - d[j];
    arriving[j] = d[j] ? ring[slot * lanes + j] : 0;
  }
}

/* Stores this period's commands u, gives the ones reaching the plant (arriving, from
 * wb_delay_lines_oldest of this period; without delay the command itself) and updates
 * the sums; returns the next head. */
static inline long wb_delay_lines_exchange(long lanes, long rows, long head, const int* d,
                                           WB_DELAY_LINE_REAL* ring,
                                           const WB_DELAY_LINE_REAL* u,
                                           const WB_DELAY_LINE_REAL* arriving,
                                           WB_DELAY_LINE_REAL* applied,
                                           WB_DELAY_LINE_REAL* in_flight) {
  long j;
  for (j = 0; j < lanes; ++j) {
    ring[head * lanes + j] = u[j];
    applied[j] = d[j] ? arriving[j] : u[j];
    in_flight[j] = d[j] ? in_flight[j] + (u[j] - arriving[j]) : in_flight[j];
  }
  return head + 1 < rows ? head + 1 : 0;
}

#endif
