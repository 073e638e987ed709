/* Embedded adaptive controller with delay compensation (Yao et al. 2019, Eqs. 5-12).
 *
 * Template of the suspension workbench (workbench/c/wb_controller.h), filled in by
 * `workbench codegen`. The control law and the adaptive law are generated from the
 * symbolic model (wb_control_gen.c); this wrapper adds the delay line: a ring buffer of
 * the commands still in flight, WB_RING_SIZE elements sized at generation time from tau
 * and the control period. The ring lives in memory the caller provides (a static array,
 * a linker section, the stack for short rings: the application decides), so that a long
 * delay does not end up on the stack by accident. No allocation, no static state: any
 * number of controllers can run side by side (reentrant), each with its own storage.
 *
 * Memory: sizeof(wb_controller) plus WB_RING_BYTES = WB_RING_SIZE * sizeof(wb_ctrl_real)
 * bytes of ring storage, here ${RING_BYTES_DOUBLE} bytes in double, ${RING_BYTES_FLOAT} bytes in float.
 * The package generator caps the delay line at WB_MAX_DELAY_STEPS control periods
 * (${MAX_BYTES_DOUBLE} bytes in double); a longer delay is refused at generation time.
 *
 * Usage:
 *   static wb_ctrl_real ring[WB_RING_SIZE];
 *   wb_controller c;
 *   if (wb_controller_init(&c, ring, WB_RING_SIZE) != WB_OK) { ... }
 *
 * Build with -Dwb_ctrl_real=float for single precision (default double); the storage
 * must be declared with the same wb_ctrl_real as the controller is built with.
 */
#ifndef WB_CONTROLLER_H
#define WB_CONTROLLER_H

#include <stddef.h>

#ifndef wb_ctrl_real
#define wb_ctrl_real double
#endif

/* Generated for: ${CONFIGURATION} */
#define WB_CONTROL_PERIOD ${CONTROL_PERIOD} /* s */
#define WB_DELAY_STEPS ${DELAY_STEPS}       /* tau / control period */
#define WB_MAX_DELAY_STEPS ${MAX_DELAY_STEPS} /* cap of the generator on WB_DELAY_STEPS */
/* Elements of ring storage wb_controller_init needs (at least 1, also without delay). */
#define WB_RING_SIZE (WB_DELAY_STEPS > 0 ? WB_DELAY_STEPS : 1)
/* Bytes of ring storage, WB_RING_SIZE * sizeof(wb_ctrl_real). */
#define WB_RING_BYTES ((size_t)WB_RING_SIZE * sizeof(wb_ctrl_real))
#define WB_THETA_HAT0 ${THETA_HAT0}         /* initial estimate of 1/m_s, 1/kg */

#if WB_DELAY_STEPS > WB_MAX_DELAY_STEPS
#error "WB_DELAY_STEPS exceeds WB_MAX_DELAY_STEPS: regenerate the package instead of editing it"
#endif

/* Status codes of wb_controller_init. */
#define WB_OK 0                    /* initialised, ready to step */
#define WB_ERR_STORAGE (-1)        /* ring storage NULL or shorter than WB_RING_SIZE */
#define WB_ERR_CONTROLLER (-2)     /* the controller pointer is NULL */

typedef struct {
  wb_ctrl_real* ring;     /* caller's storage: commands u_{k-d} ... u_{k-1}; ring[head] the
                             oldest. NULL if wb_controller_init failed. */
  size_t capacity;        /* elements of the storage (>= WB_RING_SIZE once initialised) */
  size_t head;            /* < WB_RING_SIZE */
  wb_ctrl_real in_flight; /* running sum of the ring */
  wb_ctrl_real theta_hat; /* estimate of theta = 1/m_s for this period */
  wb_ctrl_real e1, e2;    /* error coordinates of the last step (Eqs. 5-6) */
} wb_controller;

/* Empty delay line (no command before t = 0), theta_hat = WB_THETA_HAT0. ring: storage of
 * ring_length elements (at least WB_RING_SIZE; the first WB_RING_SIZE are used), owned by
 * the caller, which must stay valid and not be used otherwise while the controller runs.
 * Returns WB_OK (0), WB_ERR_STORAGE if ring is NULL or ring_length < WB_RING_SIZE, or
 * WB_ERR_CONTROLLER if c is NULL. On WB_ERR_STORAGE the controller is left not ready
 * (c->ring = NULL): wb_controller_step then commands 0 and writes nothing but *u_arriving. */
int wb_controller_init(wb_controller* c, wb_ctrl_real* ring, size_t ring_length);

/* One control period. x: measured (z_s, zdot_s, z_u, zdot_u) [m, m/s]; ref: (x1r,
 * x1r_dot, x1r_ddot) [m, m/s, m/s^2]. Returns the command u(t) [N] to send now. If
 * u_arriving is not NULL it receives the command the actuator delivers during this period,
 * u(t - tau) (the oldest in the ring; for simulation and logging). The estimate is updated
 * for the next period (Eq. 11: Euler, projection, clip). Indexes only ring[0] ..
 * ring[WB_RING_SIZE - 1] of the storage given to wb_controller_init. On a controller that
 * is not ready (init failed, or a zeroed struct never initialised) it returns 0, sets
 * *u_arriving = 0 and changes nothing. */
wb_ctrl_real wb_controller_step(wb_controller* c, const wb_ctrl_real x[4],
                                const wb_ctrl_real ref[3], wb_ctrl_real* u_arriving);

#endif
