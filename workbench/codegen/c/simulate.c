/* The discrete-time contract of a simulation as one C loop: the "c" backend.
 *
 * This file is a template of the workbench (workbench/codegen/c/simulate.c), compiled in
 * the same translation unit as the casadi-generated functions wb_parameters, wb_control
 * and wb_step of one closed loop (included before it, with the sizes WB_NX states, WB_NM
 * memory values, WB_NS logged signals, WB_NY plant outputs, WB_NP_ALL parameters defined
 * before them), so that the compiler can inline them. The loop's parameters come at run
 * time (p, in the order of workbench.codegen.casadi_loop.parameter_symbols), so one library
 * serves every parameter set of a structure: wb_parameters extends p, once per run, with
 * the numbers derived from it alone (1/m_u, ...; WB_NP_ALL in all), which wb_control and
 * wb_step read. It allocates nothing and keeps no static state; the caller owns every
 * array. Nothing here depends on which plant or controller the loop holds.
 *
 * Per RK4 step k (control period = per steps, delay = d periods):
 *   at the start of a period: the law's command, memory update and signals from the
 *   state, the reference, I = T_c * in_flight and the arriving command u_{k-d}; the plant
 *   receives u_{k-d} (the delay line, wb_delay_line.h) during the period;
 *   record the sample; one RK4 step; at the end of a period: the memory update;
 *   stop when a bounded state (flag in `bounded`) leaves [-1, 1] m or a state is not finite.
 * The law's outputs (command, memory update, signals) must be finite (the contract of
 * workbench.sim.simulation): the first that is not ends the run at its control instant,
 * before the command is used.
 */
#include <math.h>

#define WB_DELAY_LINE_REAL casadi_real
#include "wb_delay_line.h"

#define WB_DIVERGENCE_BOUND 1.0
#define WB_ROWS (WB_NX + 2 + WB_NS + WB_NY)

static void wb_call_parameters(const casadi_real* p, casadi_real* all) {
  const casadi_real* arg[wb_parameters_SZ_ARG + 1];
  casadi_real* res[wb_parameters_SZ_RES + 1];
  casadi_int iw[wb_parameters_SZ_IW + 1];
  casadi_real w[wb_parameters_SZ_W + 1];
  arg[0] = p; res[0] = all;
  wb_parameters(arg, res, iw, w, 0);
}

static void wb_call_control(const casadi_real* x, const casadi_real* ref, casadi_real integral,
                            casadi_real arriving, const casadi_real* m, const casadi_real* p,
                            casadi_real* u, casadi_real* m_next, casadi_real* signals) {
  const casadi_real* arg[wb_control_SZ_ARG + 1];
  casadi_real* res[wb_control_SZ_RES + 1];
  casadi_int iw[wb_control_SZ_IW + 1];
  casadi_real w[wb_control_SZ_W + 1];
  arg[0] = x; arg[1] = ref; arg[2] = &integral; arg[3] = &arriving; arg[4] = m;
  arg[5] = p;
  res[0] = u; res[1] = m_next; res[2] = signals;
  wb_control(arg, res, iw, w, 0);
}

/* One RK4 step and the plant's outputs at its start. */
static void wb_call_step(const casadi_real* x, casadi_real u_applied, const casadi_real* road,
                         const casadi_real* p, casadi_real* x_next, casadi_real* y) {
  const casadi_real* arg[wb_step_SZ_ARG + 1];
  casadi_real* res[wb_step_SZ_RES + 1];
  casadi_int iw[wb_step_SZ_IW + 1];
  casadi_real w[wb_step_SZ_W + 1];
  arg[0] = x; arg[1] = &u_applied; arg[2] = road; arg[3] = p;
  res[0] = x_next; res[1] = y;
  wb_step(arg, res, iw, w, 0);
}

/* The index of the first of the law's outputs (0: the command u, 1 ..: the memory
 * updates, then the signals) that is not a finite number, with its value; -1 if all are. */
static int wb_first_non_finite(casadi_real u, const casadi_real* m_next,
                               const casadi_real* signals, casadi_real* value) {
  int i;
  if (!isfinite(u)) {
    *value = u;
    return 0;
  }
  for (i = 0; i < WB_NM; ++i) {
    if (!isfinite(m_next[i])) {
      *value = m_next[i];
      return 1 + i;
    }
  }
  for (i = 0; i < WB_NS; ++i) {
    if (!isfinite(signals[i])) {
      *value = signals[i];
      return 1 + WB_NM + i;
    }
  }
  return -1;
}

/* Runs n RK4 steps from x = 0 and the memory m0 with the parameters p (every parameter
 * symbol's number, in the order the library was generated for). roads: 6 rows of n (q,
 * qdot at the start, midpoint and end of each step); refs: 3 rows (x1r, x1r_dot, x1r_ddot) of one
 * value per control period, as many as ceil(n / per); ring: d doubles (storage of the
 * delay line); bounded: WB_NX flags (1: |x_i| <= 1 m, else only finite); samples:
 * WB_ROWS rows of n (states, u, u_applied, signals, outputs); final_state: WB_NX;
 * failure: 2 doubles, written when the law fails (below).
 * Returns the number of samples written (< n if the run diverged), or -(k + 1) if an
 * output of the law at the control instant of sample k is not finite: then failure[0]
 * is that output's index (0: u, 1 ..: the memory updates, then the signals), failure[1]
 * its value, and final_state the state at that instant. Rows, not interleaved records:
 * each signal is one contiguous array. */
int wb_simulate(int n, int per, int d, double control_period, const double* p,
                const double* m0, const double* roads, const double* refs, double* ring,
                const int* bounded, double* samples, double* final_state, double* failure) {
  casadi_real x[WB_NX], x_next[WB_NX], y[WB_NY + 1];
  casadi_real m[WB_NM + 1], m_next[WB_NM + 1], signals[WB_NS + 1];
  casadi_real u = 0.0, u_applied = 0.0, all[WB_NP_ALL];
  wb_delay_line line;
  int phase = 0, period = 0, k, i;
  const long count = n, periods = (n + per - 1) / per;
  wb_call_parameters(p, all);
  for (i = 0; i < WB_NX; ++i) x[i] = 0.0;
  for (i = 0; i < WB_NM; ++i) m[i] = m_next[i] = m0[i];
  for (i = 0; i < WB_NS; ++i) signals[i] = 0.0;
  wb_delay_line_init(&line, ring, (size_t)d);
  for (k = 0; k < n; ++k) {
    casadi_real road[6];
    int ok = 1;
    for (i = 0; i < 6; ++i) road[i] = roads[i * count + k];
    if (phase == 0) {
      casadi_real ref[3];
      ref[0] = refs[period]; ref[1] = refs[periods + period]; ref[2] = refs[2 * periods + period];
      wb_call_control(x, ref, control_period * line.in_flight, wb_delay_line_oldest(&line), m,
                      all, &u, m_next, signals);
      {
        casadi_real value = 0.0;
        const int output = wb_first_non_finite(u, m_next, signals, &value);
        if (output >= 0) {
          failure[0] = output;
          failure[1] = value;
          for (i = 0; i < WB_NX; ++i) final_state[i] = x[i];
          return -(k + 1);
        }
      }
      u_applied = wb_delay_line_exchange(&line, u);
    }
    wb_call_step(x, u_applied, road, all, x_next, y);
    for (i = 0; i < WB_NX; ++i) samples[i * count + k] = x[i];
    samples[WB_NX * count + k] = u;
    samples[(WB_NX + 1) * count + k] = u_applied;
    for (i = 0; i < WB_NS; ++i) samples[(WB_NX + 2 + i) * count + k] = signals[i];
    for (i = 0; i < WB_NY; ++i) samples[(WB_NX + 2 + WB_NS + i) * count + k] = y[i];
    for (i = 0; i < WB_NX; ++i) x[i] = x_next[i];
    if (++phase == per) {
      phase = 0;
      ++period;
      for (i = 0; i < WB_NM; ++i) m[i] = m_next[i];
    }
    for (i = 0; i < WB_NX; ++i) {
      if (!isfinite(x[i]) || (bounded[i] && !(fabs(x[i]) <= WB_DIVERGENCE_BOUND))) ok = 0;
    }
    if (!ok) {
      for (i = 0; i < WB_NX; ++i) final_state[i] = x[i];
      return k + 1;
    }
  }
  for (i = 0; i < WB_NX; ++i) final_state[i] = x[i];
  return n;
}
