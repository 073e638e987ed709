/* Delay line around the generated control and adaptive laws (see wb_controller.h). */
#include "wb_controller.h"
#include "wb_control_gen.h"

int wb_controller_init(wb_controller* c, wb_ctrl_real* ring, size_t ring_length) {
  size_t i;
  if (!c) return WB_ERR_CONTROLLER;
  c->head = 0;
  c->in_flight = 0;
  c->theta_hat = (wb_ctrl_real)WB_THETA_HAT0;
  c->e1 = 0;
  c->e2 = 0;
  if (!ring || ring_length < (size_t)WB_RING_SIZE) {
    c->ring = NULL; /* not ready: wb_controller_step stays away from any storage */
    c->capacity = 0;
    return WB_ERR_STORAGE;
  }
  for (i = 0; i < (size_t)WB_RING_SIZE; ++i) ring[i] = 0;
  c->ring = ring;
  c->capacity = ring_length;
  return WB_OK;
}

wb_ctrl_real wb_controller_step(wb_controller* c, const wb_ctrl_real x[4],
                                const wb_ctrl_real ref[3], wb_ctrl_real* u_arriving) {
  const wb_ctrl_real* arg[wb_control_SZ_ARG + wb_adapt_SZ_ARG];
  wb_ctrl_real* res[wb_control_SZ_RES + wb_adapt_SZ_RES];
  casadi_int iw[wb_control_SZ_IW + wb_adapt_SZ_IW + 1];
  wb_ctrl_real w[wb_control_SZ_W + wb_adapt_SZ_W + 1];
  wb_ctrl_real integral, u, rate, arriving, next;
  if (!c->ring || c->capacity < (size_t)WB_RING_SIZE || c->head >= (size_t)WB_RING_SIZE) {
    if (u_arriving) *u_arriving = 0; /* not ready (see wb_controller_init): no command */
    return 0;
  }
  /* Compensation integral of Eq. 6 under the hold: T_c * (u_{k-d} + ... + u_{k-1}). */
  integral = (wb_ctrl_real)WB_CONTROL_PERIOD * c->in_flight;
  arg[0] = x; arg[1] = &integral; arg[2] = &c->theta_hat; arg[3] = ref;
  res[0] = &u; res[1] = &rate; res[2] = &c->e1; res[3] = &c->e2;
  wb_control(arg, res, iw, w, 0);
  if (WB_DELAY_STEPS > 0) { /* then WB_RING_SIZE == WB_DELAY_STEPS; head < WB_RING_SIZE */
    arriving = c->ring[c->head];
    c->ring[c->head] = u;
    c->head = c->head + 1 < (size_t)WB_RING_SIZE ? c->head + 1 : 0;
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
