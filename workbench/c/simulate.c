/* The discrete-time contract of a simulation as one C loop: the "c" backend.
 *
 * This file is a template of the workbench (workbench/c/simulate.c), compiled in the same
 * translation unit as the casadi-generated functions wb_control, wb_adapt and wb_step
 * (included before it), so that the compiler can inline them. It allocates nothing
 * and keeps no static state; the caller owns every array.
 *
 * Per RK4 step k (control period = per steps, delay = d periods; README, "The
 * discrete-time contract"):
 *   at the start of a period: command u_k from the state, I = T_c * (sum of the ring),
 *   the plant receives the oldest command of the ring (u_{k-d}) during the period;
 *   record the sample; one RK4 step; at the end of a period: theta_hat update;
 *   stop when |z_s| or |z_u| > 1 m or a velocity is not finite.
 */
#include <math.h>

#define WB_DIVERGENCE_BOUND 1.0

static void wb_call_control(const casadi_real* x, casadi_real integral, casadi_real theta_hat,
                            const casadi_real* ref, casadi_real* out) {
  const casadi_real* arg[wb_control_SZ_ARG + 1];
  casadi_real* res[wb_control_SZ_RES + 1];
  casadi_int iw[wb_control_SZ_IW + 1];
  casadi_real w[wb_control_SZ_W + 1];
  arg[0] = x; arg[1] = &integral; arg[2] = &theta_hat; arg[3] = ref;
  res[0] = out; res[1] = out + 1; res[2] = out + 2; res[3] = out + 3;
  wb_control(arg, res, iw, w, 0);
}

static casadi_real wb_call_adapt(casadi_real theta_hat, casadi_real rate) {
  const casadi_real* arg[wb_adapt_SZ_ARG + 1];
  casadi_real* res[wb_adapt_SZ_RES + 1];
  casadi_int iw[wb_adapt_SZ_IW + 1];
  casadi_real w[wb_adapt_SZ_W + 1];
  casadi_real next;
  arg[0] = &theta_hat; arg[1] = &rate; res[0] = &next;
  wb_adapt(arg, res, iw, w, 0);
  return next;
}

/* One RK4 step and the sample's outputs (sprung acceleration, tyre load) at its start. */
static void wb_call_step(const casadi_real* x, casadi_real u_applied, const casadi_real* road,
                         casadi_real* x_next, casadi_real* y) {
  const casadi_real* arg[wb_step_SZ_ARG + 1];
  casadi_real* res[wb_step_SZ_RES + 1];
  casadi_int iw[wb_step_SZ_IW + 1];
  casadi_real w[wb_step_SZ_W + 1];
  arg[0] = x; arg[1] = &u_applied; arg[2] = road; res[0] = x_next; res[1] = y;
  wb_step(arg, res, iw, w, 0);
}

/* Runs n RK4 steps. roads: 6 rows of n (q, qdot at the start, midpoint and end of each
 * step); refs: 3 rows (x1r, x1r_dot, x1r_ddot) of one value per control period, as
 * many as ceil(n / per); ring: d commands
 * (zeros); samples: 11 rows of n (z_s, zdot_s, z_u, zdot_u, u, u_applied, theta_hat, e1,
 * e2, acc, tire); final_state: 4. Returns the number of samples written (< n if the run
 * diverged). Rows, not interleaved records: each signal is one contiguous array. */
int wb_simulate(int n, int per, int d, double control_period, double theta_hat0,
                const double* roads, const double* refs, double* ring, double* samples,
                double* final_state) {
  casadi_real x[4] = {0.0, 0.0, 0.0, 0.0};
  casadi_real x_next[4], c[4] = {0.0, 0.0, 0.0, 0.0}, y[2];
  casadi_real theta_hat = theta_hat0, in_flight = 0.0, u_applied = 0.0;
  int head = 0, phase = 0, period = 0, k, i;
  const long m = n, periods = (n + per - 1) / per;
  for (k = 0; k < n; ++k) {
    casadi_real road[6];
    for (i = 0; i < 6; ++i) road[i] = roads[i * m + k];
    if (phase == 0) {
      casadi_real ref[3];
      ref[0] = refs[period]; ref[1] = refs[periods + period]; ref[2] = refs[2 * periods + period];
      wb_call_control(x, control_period * in_flight, theta_hat, ref, c);
      if (d > 0) {
        u_applied = ring[head];
        ring[head] = c[0];
        head = head + 1 < d ? head + 1 : 0;
        in_flight += c[0] - u_applied;
      } else {
        u_applied = c[0];
      }
    }
    wb_call_step(x, u_applied, road, x_next, y);
    samples[0 * m + k] = x[0]; samples[1 * m + k] = x[1];
    samples[2 * m + k] = x[2]; samples[3 * m + k] = x[3];
    samples[4 * m + k] = c[0]; samples[5 * m + k] = u_applied;
    samples[6 * m + k] = theta_hat; samples[7 * m + k] = c[2]; samples[8 * m + k] = c[3];
    samples[9 * m + k] = y[0]; samples[10 * m + k] = y[1];
    for (i = 0; i < 4; ++i) x[i] = x_next[i];
    if (++phase == per) {
      phase = 0;
      ++period;
      theta_hat = wb_call_adapt(theta_hat, c[1]);
    }
    if (!(fabs(x[0]) <= WB_DIVERGENCE_BOUND && fabs(x[2]) <= WB_DIVERGENCE_BOUND &&
          isfinite(x[1]) && isfinite(x[3]))) {
      for (i = 0; i < 4; ++i) final_state[i] = x[i];
      return k + 1;
    }
  }
  for (i = 0; i < 4; ++i) final_state[i] = x[i];
  return n;
}
