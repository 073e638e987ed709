/* Second-order sections applied to a signal: exactly the recurrence of
 * scipy.signal.sosfilt (direct form II transposed per section, zero initial state), for
 * the comfort weighting of a run's samples (workbench/sim/comfort.py, wk_filter) without
 * importing scipy.signal. Compiled once into the compile cache (no number in it).
 *
 *   sos: `sections` rows [b0, b1, b2, 1, a1, a2]; x, y: n samples (y may not alias x).
 */
#include <stddef.h>

int wb_sos_filter(long n, int sections, const double* sos, const double* x, double* y);

int wb_sos_filter(long n, int sections, const double* sos, const double* x, double* y) {
  double state[2 * 16];
  long k;
  int i;
  if (sections < 0 || sections > 16 || n < 0) return -1;
  for (i = 0; i < 2 * sections; ++i) state[i] = 0.0;
  for (k = 0; k < n; ++k) {
    double v = x[k];
    for (i = 0; i < sections; ++i) {
      const double* c = sos + 6 * i;
      double* w = state + 2 * i;
      const double out = c[0] * v + w[0];
      w[0] = c[1] * v - c[4] * out + w[1];
      w[1] = c[2] * v - c[5] * out;
      v = out;
    }
    y[k] = v;
  }
  return 0;
}
