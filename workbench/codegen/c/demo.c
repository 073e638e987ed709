/* Demo: the bump of Eq. 20 with the generated controller, through the generated functions.
 *
 * Template of the suspension workbench (workbench/codegen/c/demo.c). Generated for:
 * ${CONFIGURATION}.
 * The plant (RK4 step), its outputs and the bump come from wb_model.c, the controller from
 * wb_controller.c; the loop is the workbench's discrete-time contract (every state 0 at
 * t = 0, reference 0). Prints the RMS sprung acceleration and the RMS command over the
 * samples t = 0, dt, ..., T - dt and the largest |suspension travel|, which equal the
 * python backend's. Like the workbench's runs it stops when a position leaves [-1, 1] m or
 * a state is not finite (diverged=1; the numbers are then over the samples before).
 */
#include <math.h>
#include <stdio.h>

#include "wb_controller.h"
#include "wb_model.h"

#define WB_DT ${DT}
#define WB_STEPS ${STEPS}
#define WB_STEPS_PER_CONTROL ${STEPS_PER_CONTROL}
#define WB_DIVERGENCE_BOUND 1.0 /* m */

/* The plant's outputs (wb_outputs), in this order. */
#define WB_NY ${NY}
${OUTPUT_MACROS}
#define WB_Y_SPRUNG_ACC ${OUTPUT_SPRUNG_ACC}
#define WB_Y_SUSPENSION_TRAVEL ${OUTPUT_SUSPENSION_TRAVEL}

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

static void call_outputs(const double* x, double u_applied, double q, double qdot,
                         double* y) {
  const casadi_real* arg[wb_outputs_SZ_ARG + 1];
  casadi_real* res[wb_outputs_SZ_RES + 1];
  casadi_int iw[wb_outputs_SZ_IW + 1];
  casadi_real w[wb_outputs_SZ_W + 1];
  arg[0] = x; arg[1] = &u_applied; arg[2] = &q; arg[3] = &qdot; res[0] = y;
  wb_outputs(arg, res, iw, w, 0);
}

static void call_rk4(const double* x, double u_applied, const double* road, double* x_next) {
  const casadi_real* arg[wb_rk4_SZ_ARG + 1];
  casadi_real* res[wb_rk4_SZ_RES + 1];
  casadi_int iw[wb_rk4_SZ_IW + 1];
  casadi_real w[wb_rk4_SZ_W + 1];
  arg[0] = x; arg[1] = &u_applied; arg[2] = road; res[0] = x_next;
  wb_rk4(arg, res, iw, w, 0);
}

int main(void) {
  /* 1: the state is a position, bounded by WB_DIVERGENCE_BOUND (else only finite). */
  const int bounded[WB_NX] = ${BOUNDED};
  double x[WB_NX], x_next[WB_NX], y[WB_NY], road[6], a[3], b[3], c3[3];
  double sum_acc2 = 0, sum_u2 = 0, max_travel = 0, u_applied = 0;
  wb_ctrl_real xc[WB_NX], ref[3] = {0, 0, 0}, u = 0, arriving = 0;
  wb_controller controller;
  long k, samples = WB_STEPS;
  int i, diverged = 0;
  if (wb_controller_init(&controller, demo_ring, sizeof demo_ring / sizeof demo_ring[0])
      != WB_OK) {
    fprintf(stderr, "wb_controller_init failed\n");
    return 1;
  }
  for (i = 0; i < WB_NX; ++i) x[i] = 0;
  for (k = 0; k < WB_STEPS; ++k) {
    /* Road at the RK4 stage times, on the grid j*dt/2 as the workbench samples it. */
    call_bump((double)(2 * k) * (WB_DT / 2), a);
    call_bump((double)(2 * k + 1) * (WB_DT / 2), b);
    call_bump((double)(2 * k + 2) * (WB_DT / 2), c3);
    road[0] = a[0]; road[1] = a[1];   /* start: right limit of qdot */
    road[2] = b[0]; road[3] = b[1];   /* midpoint */
    road[4] = c3[0]; road[5] = c3[2]; /* end: left limit of qdot */
    if (k % WB_STEPS_PER_CONTROL == 0) {
      for (i = 0; i < WB_NX; ++i) xc[i] = (wb_ctrl_real)x[i];
      u = wb_controller_step(&controller, xc, ref, &arriving);
      u_applied = (double)arriving;
    }
    call_outputs(x, u_applied, road[0], road[1], y);
    sum_acc2 += y[WB_Y_SPRUNG_ACC] * y[WB_Y_SPRUNG_ACC];
    sum_u2 += (double)u * (double)u;
    if (fabs(y[WB_Y_SUSPENSION_TRAVEL]) > max_travel) {
      max_travel = fabs(y[WB_Y_SUSPENSION_TRAVEL]);
    }
    call_rk4(x, u_applied, road, x_next);
    for (i = 0; i < WB_NX; ++i) {
      x[i] = x_next[i];
      if (!isfinite(x[i]) || (bounded[i] && !(fabs(x[i]) <= WB_DIVERGENCE_BOUND))) {
        diverged = 1;
      }
    }
    if (diverged) {
      samples = k + 1;
      break;
    }
  }
  printf("rms_sprung_acc=%.17g\n", sqrt(sum_acc2 / (double)samples));
  printf("rms_command=%.17g\n", sqrt(sum_u2 / (double)samples));
  printf("max_suspension_travel=%.17g\n", max_travel);
  printf("samples=%ld\n", samples);
  printf("diverged=%d\n", diverged);
  printf("sizeof_wb_ctrl_real=%d\n", (int)sizeof(wb_ctrl_real));
  return 0;
}
