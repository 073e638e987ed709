/* Embedded adaptive controller with delay compensation (Yao et al. 2019, Eqs. 5-12).
 *
 * Template of the suspension workbench (workbench/c/wb_controller.h), filled in by
 * `workbench codegen`. The control law and the adaptive law are generated from the
 * symbolic model (wb_control_gen.c); this wrapper adds the delay line: a fixed-size ring
 * buffer of the commands still in flight, sized at generation time from tau and the
 * control period, in a struct the caller owns. No allocation, no static state: any number
 * of controllers can run side by side (reentrant).
 *
 * Build with -Dwb_ctrl_real=float for single precision (default double).
 */
#ifndef WB_CONTROLLER_H
#define WB_CONTROLLER_H

#ifndef wb_ctrl_real
#define wb_ctrl_real double
#endif

/* Generated for: ${CONFIGURATION} */
#define WB_CONTROL_PERIOD ${CONTROL_PERIOD} /* s */
#define WB_DELAY_STEPS ${DELAY_STEPS}       /* tau / control period */
#define WB_RING_SIZE (WB_DELAY_STEPS > 0 ? WB_DELAY_STEPS : 1)
#define WB_THETA_HAT0 ${THETA_HAT0}         /* initial estimate of 1/m_s, 1/kg */

typedef struct {
  wb_ctrl_real ring[WB_RING_SIZE]; /* commands u_{k-d} ... u_{k-1}; ring[head] the oldest */
  int head;
  wb_ctrl_real in_flight;          /* running sum of the ring */
  wb_ctrl_real theta_hat;          /* estimate of theta = 1/m_s for this period */
  wb_ctrl_real e1, e2;             /* error coordinates of the last step (Eqs. 5-6) */
} wb_controller;

/* Empty delay line (no command before t = 0), theta_hat = WB_THETA_HAT0. */
void wb_controller_init(wb_controller* c);

/* One control period. x: measured (z_s, zdot_s, z_u, zdot_u) [m, m/s]; ref: (x1r,
 * x1r_dot, x1r_ddot) [m, m/s, m/s^2]. Returns the command u(t) [N] to send now. If
 * u_arriving is not NULL it receives the command the actuator delivers during this period,
 * u(t - tau) (the oldest in the ring; for simulation and logging). The estimate is updated
 * for the next period (Eq. 11: Euler, projection, clip). */
wb_ctrl_real wb_controller_step(wb_controller* c, const wb_ctrl_real x[4],
                                const wb_ctrl_real ref[3], wb_ctrl_real* u_arriving);

#endif
