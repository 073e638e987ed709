/* A hand-written C loop of the same simulation: the speed yardstick of the benchmark.
 *
 * This file exists only to measure how close the generated c backend comes to code a
 * person would write by hand. Its equations are typed here (Eqs. 2, 5, 6, 9, 11, 12 with
 * x1r = 0, the adaptive controller with compensation and theta_hat in e2), NOT generated
 * from the model; tests/test_codegen.py checks that it agrees with the generated backend,
 * and nothing else uses it. Same contract and array layout (rows) as simulate.c.
 */
#include <math.h>

typedef struct {
  double m_s, m_u, k_s, delta_s, k_u, c_s, c_u, k1, k2, r, theta_min, theta_max;
  double dt, control_period;
} wb_reference_parameters;

static void ref_rhs(const wb_reference_parameters* p, const double* x, double u, double q,
                    double qd, double* dx) {
  double defl = x[0] - x[2], rel = x[1] - x[3];
  double fs = p->c_s * rel + p->k_s * defl + p->delta_s * defl * defl * defl;
  double ft = p->c_u * (x[3] - qd) + p->k_u * (x[2] - q);
  dx[0] = x[1];
  dx[1] = (u - fs) / p->m_s;
  dx[2] = x[3];
  dx[3] = (fs - ft - u) / p->m_u;
}

int wb_reference_simulate(const wb_reference_parameters* p, int n, int per, int d,
                          double theta_hat0, const double* roads, double* ring,
                          double* samples, double* final_state) {
  double x[4] = {0, 0, 0, 0}, k1[4], k2[4], k3[4], k4[4], xt[4];
  double th = theta_hat0, in_flight = 0, ua = 0, u = 0, rate = 0, e1 = 0, e2 = 0;
  double h = p->dt, hh = 0.5 * p->dt;
  int head = 0, phase = 0, k, i;
  const long m = n;
  for (k = 0; k < n; ++k) {
    double rd[6];
    for (i = 0; i < 6; ++i) rd[i] = roads[i * m + k];
    if (phase == 0) {
      double defl = x[0] - x[2];
      double fs = p->c_s * (x[1] - x[3]) + p->k_s * defl + p->delta_s * defl * defl * defl;
      e1 = x[0];
      e2 = x[1] + p->k1 * e1 + th * p->control_period * in_flight;
      {
        double w = -p->k1 * x[1] - p->k2 * e2 - e1;
        double raw;
        u = fs + w / th;
        raw = p->r * e2 * (w / th);
        rate = ((th >= p->theta_max && raw > 0) || (th <= p->theta_min && raw < 0)) ? 0.0 : raw;
      }
      if (d > 0) {
        ua = ring[head]; ring[head] = u; head = head + 1 < d ? head + 1 : 0;
        in_flight += u - ua;
      } else {
        ua = u;
      }
    }
    ref_rhs(p, x, ua, rd[0], rd[1], k1);
    samples[0 * m + k] = x[0]; samples[1 * m + k] = x[1]; samples[2 * m + k] = x[2];
    samples[3 * m + k] = x[3]; samples[4 * m + k] = u; samples[5 * m + k] = ua;
    samples[6 * m + k] = th; samples[7 * m + k] = e1; samples[8 * m + k] = e2;
    samples[9 * m + k] = k1[1];
    samples[10 * m + k] = p->c_u * (x[3] - rd[1]) + p->k_u * (x[2] - rd[0]);
    for (i = 0; i < 4; ++i) xt[i] = x[i] + hh * k1[i];
    ref_rhs(p, xt, ua, rd[2], rd[3], k2);
    for (i = 0; i < 4; ++i) xt[i] = x[i] + hh * k2[i];
    ref_rhs(p, xt, ua, rd[2], rd[3], k3);
    for (i = 0; i < 4; ++i) xt[i] = x[i] + h * k3[i];
    ref_rhs(p, xt, ua, rd[4], rd[5], k4);
    for (i = 0; i < 4; ++i) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    if (++phase == per) {
      double next = th + p->control_period * rate;
      phase = 0;
      th = next < p->theta_min ? p->theta_min : (next > p->theta_max ? p->theta_max : next);
    }
    if (!(fabs(x[0]) <= 1.0 && fabs(x[2]) <= 1.0 && isfinite(x[1]) && isfinite(x[3]))) {
      for (i = 0; i < 4; ++i) final_state[i] = x[i];
      return k + 1;
    }
  }
  for (i = 0; i < 4; ++i) final_state[i] = x[i];
  return n;
}
