/* The controller on a Cortex-M4F: the smallest firmware that links it (suspension
 * workbench template, workbench/codegen/c/firmware_main.c; `make firmware`).
 *
 * Generated for: ${CONFIGURATION}; ${PRECISION}.
 * The measurement and the command are volatile globals standing in for the application's
 * drivers; the loop stands in for the timer interrupt of period WB_CONTROL_PERIOD. Linked
 * with newlib (nosys.specs), it shows what the controller pulls in: the size of the
 * firmware, and (in float) that no double-precision helper (__aeabi_d*) is linked.
 */
${FP_PRAGMAS}
#include "wb_controller.h"

static wb_ctrl_real firmware_ring[WB_RING_SIZE]; /* the delay line's storage */
static wb_controller firmware_controller;
volatile wb_ctrl_real firmware_state[WB_NX];     /* the sensors' driver writes here */
volatile wb_ctrl_real firmware_command;          /* the actuator's driver reads here */
volatile int firmware_status;

int main(void) {
  wb_ctrl_real x[WB_NX], ref[3] = {0, 0, 0}, u = 0;
  /* the actuator rating's limits; set limits.x_abs_max and x_step_max to the sensors' */
  const wb_controller_limits limits = wb_controller_default_limits();
  int i;
  if (wb_controller_init(&firmware_controller, firmware_ring, WB_RING_SIZE, &limits) != WB_OK) {
    return 1;
  }
  for (;;) { /* every WB_CONTROL_PERIOD seconds */
    for (i = 0; i < WB_NX; ++i) x[i] = firmware_state[i];
    firmware_status = wb_controller_step(&firmware_controller, x, ref, &u, NULL);
    firmware_command = u;
  }
}
