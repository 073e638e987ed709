/* The discrete-time contract of simulate.c for many runs at once: lanes = runs.
 *
 * Template of the suspension workbench (workbench/codegen/c/simulate_lanes.c), compiled in
 * the translation unit of simulate.c (after it: the sizes, the delay line (its lanes form,
 * wb_delay_lines_*, in wb_delay_line.h) and the
 * casadi-generated functions are defined there) together with the lane forms
 * wb_parameters_lanes, wb_control_lanes and wb_step_lanes of the same casadi Functions
 * (workbench.codegen.lane_code: structure-of-arrays, element r of lane j at
 * [r * lanes + j], one loop over the lanes the compiler vectorises). Every lane runs
 * exactly the loop of wb_simulate — same operations, same order — with its own parameters
 * p, its own delay d and its own delay line; the road and the reference are common to
 * the lanes of a call. A lane keeps no samples: it accumulates the one-pass reductions of
 * workbench.sim.metrics.Reductions instead (sums of squares and peaks of every plant
 * output, the settling index, the tracking error's sum of squares, the comfort sums), so
 * a call's memory does not grow with its duration (but for the comfort window's ring). A
 * lane that leaves the sane region stops there: its step count and final state are
 * recorded, and it is parked at rest (still computed, as SIMD lanes are, but its
 * reductions past that step mean nothing: the caller reports no metrics for it); the
 * call ends when every lane has stopped or after n steps. A lane whose law gives an output
 * (command, memory update, signal) that is not finite stops at that control instant, as
 * wb_simulate does (the contract of workbench.sim.simulation), before its command enters
 * its delay line: it is parked the same way, and the call returns -(1 + the first such
 * lane). No allocation besides a variable-length array of the lanes' delay lines on the
 * stack; no static state; the caller owns every array.
 */
#include <float.h>

#define WB_REDUCTIONS (2 * WB_NY + 6)
/* Second-order sections of the comfort weighting (ISO 2631-1 Wk: 4; fewer are padded
 * with identity sections by the caller). */
#define WB_SECTIONS 4

/* Doubles of work storage wb_simulate_lanes needs for `lanes` lanes. */
int wb_lanes_work_size(int lanes) {
  return lanes * (WB_NP_ALL + 2 * WB_NX + WB_NY + 2 * WB_NM + WB_NS + 10 + 2 * WB_SECTIONS);
}

/* Runs `lanes` runs of n RK4 steps from x = 0.
 *   d: lanes delays (control periods); p: WB_NP rows of lanes (each lane's parameters);
 *   m0: WB_NM rows of lanes; roads: 6 rows of n, refs: 3 rows of ceil(n / per) (common);
 *   ring: ring_rows rows of lanes (ring_rows >= every d, >= 1): the lanes' delay lines;
 *   bounded: WB_NX flags; tracked: the tracked state's index or -1; settle_row: the plant
 *   output whose settling index is kept (sprung_acc); fraction: the settling band;
 *   sos: WB_SECTIONS rows [b0, b1, b2, 1, a1, a2] of the comfort weighting of the settle
 *   row (weighted: 0 for none), window: the samples of its running window (N >= 1) and
 *   window_ring: window rows of lanes;
 *   work: wb_lanes_work_size(lanes) doubles.
 * Writes reductions: WB_REDUCTIONS rows of lanes — rows 0 .. WB_NY-1 the sums of squares
 * of the outputs, WB_NY .. 2 WB_NY-1 their max |y|, then the settling index (-1: none) and
 * the tracking error's sum of squares, then the comfort reductions of
 * workbench.sim.metrics.Reductions (sum of squares, of fourth powers and max |a| of the
 * weighted settle row a, max over k of the sum of the last `window` squares); steps: the samples each lane took (< n: diverged);
 * final_state: WB_NX rows of lanes. Returns the number of lanes that diverged, or, if a
 * lane's law gave an output that is not finite, -(1 + j) for the first such lane j (the
 * earliest control instant, then the lowest j): its steps[j] is the sample of that instant
 * and its final_state the state there; the single run wb_simulate of that lane fails at
 * the same instant and says which output. */
int wb_simulate_lanes(int lanes, int n, int per, double control_period, const int* d,
                      const double* p, const double* m0, const double* roads,
                      const double* refs, double* ring, int ring_rows, const int* bounded,
                      int tracked, int settle_row, double fraction, int weighted,
                      const double* sos, int window, double* window_ring, double* work,
                      double* reductions, int* steps, double* final_state) {
  const long L = lanes, count = n, periods = (n + per - 1) / per;
  double* all = work;
  double* x = all + WB_NP_ALL * L;
  double* x_next = x + WB_NX * L;
  double* y = x_next + WB_NX * L;
  double* m = y + WB_NY * L;
  double* m_next = m + WB_NM * L;
  double* signals = m_next + WB_NM * L;
  double* u = signals + WB_NS * L;
  double* u_applied = u + L;
  double* integral = u_applied + L;
  double* arriving = integral + L;
  double* sampled = arriving + L;   /* the tracked state at this period's control instant */
  double* peak = sampled + L;
  double* alive = peak + L;         /* 1: still running, 0: stopped */
  double* bad = alive + L;
  double* sum_squares = reductions;
  double* max_abs = reductions + WB_NY * L;
  double* settle = reductions + 2 * WB_NY * L;
  double* tracking = settle + L;
  double limit[WB_NX];
  double road[6], ref[3];
  double* cumulative = bad + L;    /* c_k: the running sum of the weighted squares */
  double* filter = cumulative + L; /* the sections' states w1, w2: 2 WB_SECTIONS rows */
  double* weighted_squares = tracking + L;
  double* weighted_fourth = weighted_squares + L;
  double* weighted_max = weighted_fourth + L;
  double* window_max = weighted_max + L;
  double* in_flight = filter + 2 * WB_SECTIONS * L; /* each lane's delay line: its sum, */
  const long size = ring_rows;      /* its ring: ring[slot * lanes + j], one head for all */
  long head = 0;
  int phase = 0, period = 0, running = lanes, diverged = 0, law_failure = -1, k, i;
  long j;
  {
    const double* in[1];
    double* out[1];
    in[0] = p; out[0] = all;
    wb_parameters_lanes(lanes, in, out);
  }
  for (i = 0; i < WB_NX; ++i) limit[i] = bounded[i] ? WB_DIVERGENCE_BOUND : DBL_MAX;
  for (j = 0; j < WB_NX * L; ++j) x[j] = 0.0;
  for (j = 0; j < WB_NM * L; ++j) m[j] = m_next[j] = m0[j];
  for (j = 0; j < WB_NS * L; ++j) signals[j] = 0.0;
  for (j = 0; j < WB_REDUCTIONS * L; ++j) reductions[j] = 0.0;
  for (j = 0; j < (2 * WB_SECTIONS + 1) * L; ++j) cumulative[j] = 0.0;
  for (j = 0; j < size * L; ++j) ring[j] = 0.0;
  for (j = 0; j < L; ++j) {
    in_flight[j] = 0.0;
    settle[j] = -1.0;
    peak[j] = 0.0;
    alive[j] = 1.0;
    sampled[j] = 0.0;
    steps[j] = n;
  }
  for (k = 0; k < n && running; ++k) {
    int any = 0;
    const double sample = (double)k;
    for (i = 0; i < 6; ++i) road[i] = roads[i * count + k];
    if (phase == 0) {
      const double* in[6];
      double* out[3];
      ref[0] = refs[period]; ref[1] = refs[periods + period]; ref[2] = refs[2 * periods + period];
      for (j = 0; j < L; ++j) integral[j] = control_period * in_flight[j];
      wb_delay_lines_oldest(L, size, head, d, ring, arriving);
      in[0] = x; in[1] = ref; in[2] = integral; in[3] = arriving; in[4] = m; in[5] = all;
      out[0] = u; out[1] = m_next; out[2] = signals;
      wb_control_lanes(lanes, in, out);
      /* The law's outputs must be finite: a lane whose are not stops at this control
       * instant (before its command enters the delay line) with the samples it took.
       * Flags as selects (vectorised; |nan| <= DBL_MAX is false), the lanes visited only
       * if one is set. */
      {
        int any_failed = 0;
#pragma GCC ivdep
        for (j = 0; j < L; ++j) {
          double flag = fabs(u[j]) <= DBL_MAX ? 0.0 : 1.0;
          for (i = 0; i < WB_NM; ++i) flag += fabs(m_next[i * L + j]) <= DBL_MAX ? 0.0 : 1.0;
          for (i = 0; i < WB_NS; ++i) flag += fabs(signals[i * L + j]) <= DBL_MAX ? 0.0 : 1.0;
          bad[j] = flag * alive[j];
        }
        for (j = 0; j < L; ++j) any_failed |= bad[j] != 0.0;
        for (j = 0; any_failed && j < L; ++j) {
          if (bad[j] == 0.0) continue;
          steps[j] = k;
          for (i = 0; i < WB_NX; ++i) {
            final_state[i * L + j] = x[i * L + j];
            x[i * L + j] = 0.0;
          }
          for (i = 0; i < WB_NM; ++i) m[i * L + j] = m_next[i * L + j] = m0[i * L + j];
          for (i = 0; i < WB_NS; ++i) signals[i * L + j] = 0.0;
          for (i = 0; i < size; ++i) ring[i * L + j] = 0.0;
          u[j] = arriving[j] = in_flight[j] = 0.0;
          alive[j] = 0.0;
          --running;
          if (law_failure < 0) law_failure = (int)j;
        }
      }
      head = wb_delay_lines_exchange(L, size, head, d, ring, u, arriving, u_applied, in_flight);
      if (tracked >= 0)
        for (j = 0; j < L; ++j) sampled[j] = x[tracked * L + j];
    }
    {
      const double* in[4];
      double* out[2];
      in[0] = x; in[1] = u_applied; in[2] = road; in[3] = all;
      out[0] = x_next; out[1] = y;
      wb_step_lanes(lanes, in, out);
    }
    /* One pass over the lanes: the reductions of sample k (the state before the step,
     * the outputs at its start) and whether the new state left the sane region (not
     * finite, or a bounded state beyond the bound). Its arrays do not overlap. */
#pragma GCC ivdep
    for (j = 0; j < L; ++j) {
      const double magnitude = fabs(y[settle_row * L + j]);
      const double e = sampled[j] - ref[0];
      double flag = 0.0;
      for (i = 0; i < WB_NY; ++i) {
        const double v = y[i * L + j], a = fabs(v);
        sum_squares[i * L + j] += v * v;
        max_abs[i * L + j] = a > max_abs[i * L + j] ? a : max_abs[i * L + j];
      }
      /* Locals, so that the selects are if-converted (vectorised). */
      const double top = magnitude > peak[j] ? magnitude : peak[j], last = settle[j];
      peak[j] = top;
      settle[j] = magnitude > fraction * top ? sample : last;
      tracking[j] += e * e;
      for (i = 0; i < WB_NX; ++i) flag += fabs(x_next[i * L + j]) <= limit[i] ? 0.0 : 1.0;
      bad[j] = flag * alive[j];
    }
    if (weighted) {
      /* The comfort weighting of z̈_s, exactly scipy.signal.sosfilt (direct form II
       * transposed per section), and its reductions (workbench.sim.metrics.Reductions). */
      const long slot = k % window;
#pragma GCC ivdep
      for (j = 0; j < L; ++j) {
        double v = y[settle_row * L + j], a, square, sum;
        for (i = 0; i < WB_SECTIONS; ++i) {
          const double* c = sos + 6 * i;
          double* w1 = filter + 2 * i * L;
          double* w2 = w1 + L;
          const double out = c[0] * v + w1[j];
          w1[j] = c[1] * v - c[4] * out + w2[j];
          w2[j] = c[2] * v - c[5] * out;
          v = out;
        }
        a = fabs(v);
        square = v * v;
        weighted_squares[j] += square;
        weighted_fourth[j] += square * square;
        weighted_max[j] = a > weighted_max[j] ? a : weighted_max[j];
        cumulative[j] += square;
        sum = k >= window ? cumulative[j] - window_ring[slot * L + j] : cumulative[j];
        window_ring[slot * L + j] = cumulative[j];
        window_max[j] = sum > window_max[j] ? sum : window_max[j];
      }
    }
    for (j = 0; j < L; ++j) any |= bad[j] != 0.0;
    {
      double* swap = x; x = x_next; x_next = swap;
    }
    if (++phase == per) {
      double* swap = m; m = m_next; m_next = swap;
      phase = 0;
      ++period;
    }
    if (!any) continue;
    for (j = 0; j < L; ++j) {
      if (bad[j] == 0.0) continue;
      /* Stopped: the record kept, the lane parked at rest (its numbers stay finite, so
       * the SIMD lanes beside it run at full speed) and never counted again. */
      steps[j] = k + 1;
      for (i = 0; i < WB_NX; ++i) {
        final_state[i * L + j] = x[i * L + j];
        x[i * L + j] = 0.0;
      }
      for (i = 0; i < WB_NM; ++i) m[i * L + j] = m_next[i * L + j] = m0[i * L + j];
      for (i = 0; i < size; ++i) ring[i * L + j] = 0.0;
      in_flight[j] = 0.0;
      alive[j] = 0.0;
      --running;
      ++diverged;
    }
  }
  for (j = 0; j < L; ++j)
    if (alive[j] != 0.0)
      for (i = 0; i < WB_NX; ++i) final_state[i * L + j] = x[i * L + j];
  return law_failure >= 0 ? -(1 + law_failure) : diverged;
}
