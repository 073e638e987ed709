/* The generated law around its memory and the delay line (see wb_controller.h). */
#include "wb_controller.h"
#include "wb_control_gen.h"

/* Ready: initialised on storage of at least WB_RING_SIZE elements, the line intact. */
static int wb_controller_ready(const wb_controller* c) {
  return c && c->line.ring && c->capacity >= (size_t)WB_RING_SIZE
         && c->line.size == (size_t)WB_DELAY_STEPS && c->line.head < (size_t)WB_RING_SIZE;
}

int wb_controller_init(wb_controller* c, wb_ctrl_real* ring, size_t ring_length) {
  const double initial[WB_MEMORY_SIZE] = WB_INITIAL_MEMORY;
  int i;
  if (!c) return WB_ERR_CONTROLLER;
  for (i = 0; i < WB_MEMORY_SIZE; ++i) c->memory[i] = (wb_ctrl_real)initial[i];
  for (i = 0; i < WB_SIGNALS_SIZE; ++i) c->signals[i] = 0;
  if (!ring || ring_length < (size_t)WB_RING_SIZE) {
    /* not ready: wb_controller_step stays away from any storage */
    c->line.ring = NULL;
    c->line.size = 0;
    c->line.head = 0;
    c->line.in_flight = 0;
    c->capacity = 0;
    return WB_ERR_STORAGE;
  }
  wb_delay_line_init(&c->line, ring, (size_t)WB_DELAY_STEPS);
  c->capacity = ring_length;
  return WB_OK;
}

wb_ctrl_real wb_controller_step(wb_controller* c, const wb_ctrl_real x[WB_NX],
                                const wb_ctrl_real ref[3], wb_ctrl_real* u_arriving) {
  const wb_ctrl_real* arg[wb_control_SZ_ARG + 1];
  wb_ctrl_real* res[wb_control_SZ_RES + 1];
  casadi_int iw[wb_control_SZ_IW + 1];
  wb_ctrl_real w[wb_control_SZ_W + 1];
  wb_ctrl_real integral, arriving, u = 0, next[WB_MEMORY_SIZE];
  int i;
  if (!wb_controller_ready(c)) {
    if (u_arriving) *u_arriving = 0; /* not ready (see wb_controller_init): no command */
    return 0;
  }
  /* The same order as the simulation loop: I and u_{k-d} before the law, then the
   * exchange; the memory update in its own array (the law still reads the memory). */
  integral = (wb_ctrl_real)WB_CONTROL_PERIOD * c->line.in_flight;
  arriving = wb_delay_line_oldest(&c->line);
  arg[0] = x; arg[1] = ref; arg[2] = &integral; arg[3] = &arriving; arg[4] = c->memory;
  res[0] = &u; res[1] = next; res[2] = c->signals;
  wb_control(arg, res, iw, w, 0);
  arriving = wb_delay_line_exchange(&c->line, u);
  for (i = 0; i < WB_NM; ++i) c->memory[i] = next[i];
  if (u_arriving) *u_arriving = arriving;
  return u;
}
