/* Demo: the bump of Eq. 20 (or a road file) with the generated controller, through the
 * generated functions.
 *
 * Template of the suspension workbench (workbench/codegen/c/demo.c). Generated for:
 * ${CONFIGURATION}; controller in ${PRECISION}.
 * The plant (RK4 step, in double), its outputs and the bump come from wb_model.c, the
 * controller from wb_controller.c; the loop is the workbench's discrete-time contract
 * (every state 0 at t = 0, reference 0). Prints the RMS sprung acceleration and the RMS
 * command over the samples t = 0, dt, ..., T - dt, the largest |suspension travel| (with
 * the bump and in double these equal the python backend's), the law's memory at the start
 * and the end, and how many steps reported a status. Like the workbench's runs it stops
 * when a position leaves [-1, 1] m or a state is not finite (diverged=1).
 *
 *   ./demo            the bump of Eq. 20
 *   ./demo ROAD.csv   a road of `workbench road --step <dt/2> --duration <T>`: a header
 *                     line, then t,q,qdot at t = 0, dt/2, dt, ... (2 * WB_STEPS + 1 rows)
 */
${FP_PRAGMAS}
#include <math.h>
#include <stdio.h>

#include "wb_controller.h"
#include "wb_model.h"

#define WB_DT ${DT}
#define WB_STEPS ${STEPS}
#define WB_STEPS_PER_CONTROL ${STEPS_PER_CONTROL}
#define WB_DIVERGENCE_BOUND 1.0 /* m */
#define WB_ROAD_ROWS (2L * WB_STEPS + 1)

/* The plant's outputs (wb_outputs), in this order. */
#define WB_NY ${NY}
${OUTPUT_MACROS}
#define WB_Y_SPRUNG_ACC ${OUTPUT_SPRUNG_ACC}
#define WB_Y_SUSPENSION_TRAVEL ${OUTPUT_SUSPENSION_TRAVEL}

/* The controller's delay line, WB_RING_BYTES bytes, owned by the application. In static
 * storage (.bss, zeroed at load, placed by the linker) rather than on the stack: that
 * works for every ring the generator allows, while a stack is often 1 MB (Windows,
 * threads) or a few kB (microcontrollers) and overflows without a message. With the road
 * file's samples, the only writable static state of the package: the controller keeps
 * none (a second controller needs only a second array). */
static wb_ctrl_real demo_ring[WB_RING_SIZE];
static double demo_road[WB_ROAD_ROWS][2]; /* q, qdot at t = j dt/2 (a road file) */

static void call_bump(double t, double* out) {
  const double* arg[wb_bump_SZ_ARG + 1];
  double* res[wb_bump_SZ_RES + 1];
  int iw[wb_bump_SZ_IW + 1];
  double w[wb_bump_SZ_W + 1];
  arg[0] = &t; res[0] = out;
  wb_bump(arg, res, iw, w, 0);
}

static void call_outputs(const double* x, double u_applied, double q, double qdot,
                         double* y) {
  const double* arg[wb_outputs_SZ_ARG + 1];
  double* res[wb_outputs_SZ_RES + 1];
  int iw[wb_outputs_SZ_IW + 1];
  double w[wb_outputs_SZ_W + 1];
  arg[0] = x; arg[1] = &u_applied; arg[2] = &q; arg[3] = &qdot; res[0] = y;
  wb_outputs(arg, res, iw, w, 0);
}

static void call_rk4(const double* x, double u_applied, const double* road, double* x_next) {
  const double* arg[wb_rk4_SZ_ARG + 1];
  double* res[wb_rk4_SZ_RES + 1];
  int iw[wb_rk4_SZ_IW + 1];
  double w[wb_rk4_SZ_W + 1];
  arg[0] = x; arg[1] = &u_applied; arg[2] = road; res[0] = x_next;
  wb_rk4(arg, res, iw, w, 0);
}

/* Reads the road file into demo_road; 0 on success. */
static int read_road(const char* path) {
  char header[256];
  double t;
  long j;
  FILE* file = fopen(path, "r");
  if (!file) {
    fprintf(stderr, "cannot open %s\n", path);
    return 1;
  }
  if (!fgets(header, sizeof header, file)) {
    fclose(file);
    fprintf(stderr, "%s is empty\n", path);
    return 1;
  }
  for (j = 0; j < WB_ROAD_ROWS; ++j) {
    if (fscanf(file, "%lf,%lf,%lf", &t, &demo_road[j][0], &demo_road[j][1]) != 3
        || fabs(t - (double)j * (WB_DT / 2)) > 1e-6 * WB_DT) {
      fclose(file);
      fprintf(stderr, "%s: row %ld is not t = %.10g (need %ld rows at dt/2 = %.10g s)\n",
              path, j + 2, (double)j * (WB_DT / 2), WB_ROAD_ROWS, WB_DT / 2);
      return 1;
    }
  }
  fclose(file);
  return 0;
}

int main(int argc, char** argv) {
  /* 1: the state is a position, bounded by WB_DIVERGENCE_BOUND (else only finite). */
  const int bounded[WB_NX] = ${BOUNDED};
  double x[WB_NX], x_next[WB_NX], y[WB_NY], road[6], a[3], b[3], c3[3];
  double sum_acc2 = 0, sum_u2 = 0, max_travel = 0, u_applied = 0;
  wb_ctrl_real xc[WB_NX], ref[3] = {0, 0, 0}, u = 0, arriving = 0;
  wb_controller controller;
  const wb_controller_limits limits = wb_controller_default_limits();
  long k, samples = WB_STEPS, flagged = 0;
  int i, diverged = 0, status, from_file = argc > 1;
  if (from_file && read_road(argv[1]) != 0) return 2;
  if (wb_controller_init(&controller, demo_ring, sizeof demo_ring / sizeof demo_ring[0],
                         &limits) != WB_OK) {
    fprintf(stderr, "wb_controller_init failed\n");
    return 1;
  }
  for (i = 0; i < WB_NM; ++i) {
    printf("memory_initial_%d=%.17g\n", i, (double)controller.memory[i]);
  }
  for (i = 0; i < WB_NX; ++i) x[i] = 0;
  for (k = 0; k < WB_STEPS; ++k) {
    /* Road at the RK4 stage times, on the grid j*dt/2 as the workbench samples it. */
    if (from_file) {
      road[0] = demo_road[2 * k][0]; road[1] = demo_road[2 * k][1];
      road[2] = demo_road[2 * k + 1][0]; road[3] = demo_road[2 * k + 1][1];
      road[4] = demo_road[2 * k + 2][0]; road[5] = demo_road[2 * k + 2][1];
    } else {
      call_bump((double)(2 * k) * (WB_DT / 2), a);
      call_bump((double)(2 * k + 1) * (WB_DT / 2), b);
      call_bump((double)(2 * k + 2) * (WB_DT / 2), c3);
      road[0] = a[0]; road[1] = a[1];   /* start: right limit of qdot */
      road[2] = b[0]; road[3] = b[1];   /* midpoint */
      road[4] = c3[0]; road[5] = c3[2]; /* end: left limit of qdot */
    }
    if (k % WB_STEPS_PER_CONTROL == 0) {
      for (i = 0; i < WB_NX; ++i) xc[i] = (wb_ctrl_real)x[i];
      status = wb_controller_step(&controller, xc, ref, &u, &arriving);
      if (status < 0) {
        fprintf(stderr, "wb_controller_step failed (%d)\n", status);
        return 1;
      }
      flagged += status != WB_OK;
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
  printf("flagged_steps=%ld\n", flagged);
  for (i = 0; i < WB_NM; ++i) {
    printf("memory_final_%d=%.17g\n", i, (double)controller.memory[i]);
    /* the compensated value: memory minus its rounding error */
    printf("memory_exact_%d=%.17g\n", i,
           (double)controller.memory[i] - (double)controller.memory_error[i]);
  }
  printf("sizeof_wb_ctrl_real=%d\n", (int)sizeof(wb_ctrl_real));
  return 0;
}
