/* Delay line around the generated control and adaptive laws (see wb_controller.h). */
#include "wb_controller.h"
#include "wb_control_gen.h"

void wb_controller_init(wb_controller* c) {
  int i;
  for (i = 0; i < WB_RING_SIZE; ++i) c->ring[i] = 0;
  c->head = 0;
  c->in_flight = 0;
  c->theta_hat = (wb_ctrl_real)WB_THETA_HAT0;
  c->e1 = 0;
  c->e2 = 0;
}

wb_ctrl_real wb_controller_step(wb_controller* c, const wb_ctrl_real x[4],
                                const wb_ctrl_real ref[3], wb_ctrl_real* u_arriving) {
  const wb_ctrl_real* arg[wb_control_SZ_ARG + wb_adapt_SZ_ARG];
  wb_ctrl_real* res[wb_control_SZ_RES + wb_adapt_SZ_RES];
  casadi_int iw[wb_control_SZ_IW + wb_adapt_SZ_IW + 1];
  wb_ctrl_real w[wb_control_SZ_W + wb_adapt_SZ_W + 1];
  /* Compensation integral of Eq. 6 under the hold: T_c * (u_{k-d} + ... + u_{k-1}). */
  wb_ctrl_real integral = (wb_ctrl_real)WB_CONTROL_PERIOD * c->in_flight;
  wb_ctrl_real u, rate, arriving, next;
  arg[0] = x; arg[1] = &integral; arg[2] = &c->theta_hat; arg[3] = ref;
  res[0] = &u; res[1] = &rate; res[2] = &c->e1; res[3] = &c->e2;
  wb_control(arg, res, iw, w, 0);
  if (WB_DELAY_STEPS > 0) {
    arriving = c->ring[c->head];
    c->ring[c->head] = u;
    c->head = c->head + 1 < WB_DELAY_STEPS ? c->head + 1 : 0;
    c->in_flight += u - arriving;
  } else {
    arriving = u;
  }
  arg[0] = &c->theta_hat; arg[1] = &rate; res[0] = &next;
  wb_adapt(arg, res, iw, w, 0);
  c->theta_hat = next;
  if (u_arriving) *u_arriving = arriving;
  return u;
}
