/* Demo: the bump of Eq. 20 with the adaptive controller, through the generated functions.
 *
 * Template of the suspension workbench (workbench/c/demo.c). The plant (RK4 step of Eq. 2),
 * the outputs and the bump come from wb_model.c, the controller from wb_controller.c; the
 * loop is the workbench's discrete-time contract. Prints the RMS sprung acceleration over
 * the samples t = 0, dt, ..., T - dt, which equals the python backend's.
 */
#include <math.h>
#include <stdio.h>

#include "wb_controller.h"
#include "wb_model.h"

#define WB_DT ${DT}
#define WB_STEPS ${STEPS}
#define WB_STEPS_PER_CONTROL ${STEPS_PER_CONTROL}

/* The controller's delay line, WB_RING_BYTES bytes, owned by the application. In static
 * storage (.bss, zeroed at load, placed by the linker) rather than on the stack: that
 * works for every ring the generator allows (up to WB_MAX_DELAY_STEPS elements,
 * ${MAX_BYTES_DOUBLE} bytes in double), while a stack is often 1 MB (Windows, threads)
 * or a few kB (microcontrollers) and overflows without a message. The only writable
 * static state of the package: the controller keeps none (a second controller needs
 * only a second array). */
static wb_ctrl_real demo_ring[WB_RING_SIZE];

static void call_bump(double t, double* out) {
  const casadi_real* arg[wb_bump_SZ_ARG + 1];
  casadi_real* res[wb_bump_SZ_RES + 1];
  casadi_int iw[wb_bump_SZ_IW + 1];
  casadi_real w[wb_bump_SZ_W + 1];
  arg[0] = &t; res[0] = out;
  wb_bump(arg, res, iw, w, 0);
}

int main(void) {
  double x[4] = {0, 0, 0, 0}, x_next[4], y[2], road[6], a[3], b[3], c3[3];
  double sum_acc2 = 0, sum_u2 = 0, max_travel = 0;
  wb_ctrl_real xc[4], ref[3] = {0, 0, 0}, u = 0, arriving = 0;
  double u_applied = 0;
  wb_controller controller;
  long k;
  int i;
  if (wb_controller_init(&controller, demo_ring, sizeof demo_ring / sizeof demo_ring[0])
      != WB_OK) {
    fprintf(stderr, "wb_controller_init failed\n");
    return 1;
  }
  for (k = 0; k < WB_STEPS; ++k) {
    /* Road at the RK4 stage times, on the grid j*dt/2 as the workbench samples it. */
    call_bump((2 * k) * (WB_DT / 2), a);
    call_bump((2 * k + 1) * (WB_DT / 2), b);
    call_bump((2 * k + 2) * (WB_DT / 2), c3);
    road[0] = a[0]; road[1] = a[1];   /* start: right limit of qdot */
    road[2] = b[0]; road[3] = b[1];   /* midpoint */
    road[4] = c3[0]; road[5] = c3[2]; /* end: left limit of qdot */
    if (k % WB_STEPS_PER_CONTROL == 0) {
      for (i = 0; i < 4; ++i) xc[i] = (wb_ctrl_real)x[i];
      u = wb_controller_step(&controller, xc, ref, &arriving);
      u_applied = (double)arriving;
    }
    {
      const casadi_real* arg[wb_outputs_SZ_ARG + 1];
      casadi_real* res[wb_outputs_SZ_RES + 1];
      casadi_int iw[wb_outputs_SZ_IW + 1];
      casadi_real w[wb_outputs_SZ_W + 1];
      arg[0] = x; arg[1] = &u_applied; arg[2] = &road[0]; arg[3] = &road[1]; res[0] = y;
      wb_outputs(arg, res, iw, w, 0);
    }
    sum_acc2 += y[0] * y[0];
    sum_u2 += (double)u * (double)u;
    if (fabs(x[0] - x[2]) > max_travel) max_travel = fabs(x[0] - x[2]);
    {
      const casadi_real* arg[wb_rk4_SZ_ARG + 1];
      casadi_real* res[wb_rk4_SZ_RES + 1];
      casadi_int iw[wb_rk4_SZ_IW + 1];
      casadi_real w[wb_rk4_SZ_W + 1];
      arg[0] = x; arg[1] = &u_applied; arg[2] = road; res[0] = x_next;
      wb_rk4(arg, res, iw, w, 0);
    }
    for (i = 0; i < 4; ++i) x[i] = x_next[i];
  }
  printf("rms_sprung_acc=%.17g\n", sqrt(sum_acc2 / WB_STEPS));
  printf("rms_command=%.17g\n", sqrt(sum_u2 / WB_STEPS));
  printf("max_suspension_travel=%.17g\n", max_travel);
  printf("sizeof_wb_ctrl_real=%d\n", (int)sizeof(wb_ctrl_real));
  return 0;
}
