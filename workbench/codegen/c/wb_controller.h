/* Embedded controller: ${CONTROLLER_LABEL} (${CONTROLLER_NAME}), for ${PLANT_LABEL}
 * (${PLANT_NAME}).
 *
 * Template of the suspension workbench (workbench/codegen/c/wb_controller.h), filled in by
 * `workbench codegen` from one closed loop. The law (command, memory update and logged
 * signals) is generated from its symbolic form as one function, wb_control
 * (wb_control_gen.c); this wrapper keeps the law's memory and last signals and the delay
 * line (wb_delay_line.h, the same C delay line as the workbench's simulation loop): a ring
 * of the commands still in flight, WB_RING_SIZE elements sized at generation time from tau
 * and the control period. The ring lives in memory the caller provides (a static array, a
 * linker section, the stack for short rings: the application decides), so that a long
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
 *   every WB_CONTROL_PERIOD seconds: u = wb_controller_step(&c, x, ref, NULL);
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

/* The delay line in wb_ctrl_real (include this header before wb_delay_line.h). */
#define WB_DELAY_LINE_REAL wb_ctrl_real
#include "wb_delay_line.h"

/* Generated for: ${CONFIGURATION} */
#define WB_CONTROL_PERIOD ${CONTROL_PERIOD} /* s */
#define WB_DELAY_STEPS ${DELAY_STEPS}       /* tau / control period */
#define WB_MAX_DELAY_STEPS ${MAX_DELAY_STEPS} /* cap of the generator on WB_DELAY_STEPS */
/* Elements of ring storage wb_controller_init needs (at least 1, also without delay). */
#define WB_RING_SIZE (WB_DELAY_STEPS > 0 ? WB_DELAY_STEPS : 1)
/* Bytes of ring storage, WB_RING_SIZE * sizeof(wb_ctrl_real). */
#define WB_RING_BYTES ((size_t)WB_RING_SIZE * sizeof(wb_ctrl_real))

#if WB_DELAY_STEPS > WB_MAX_DELAY_STEPS
#error "WB_DELAY_STEPS exceeds WB_MAX_DELAY_STEPS: regenerate the package instead of editing it"
#endif

/* The measured state x[WB_NX] that wb_controller_step reads, in this order. */
#define WB_NX ${NX}
${STATE_MACROS}

/* The law's memory m (WB_NM values, carried from one period to the next) and its
 * values at t = 0, in this order (WB_MEMORY_SIZE: array length, at least 1). */
#define WB_NM ${NM}
${MEMORY_MACROS}
#define WB_MEMORY_SIZE (WB_NM > 0 ? WB_NM : 1)
#define WB_INITIAL_MEMORY ${INITIAL_MEMORY}

/* The law's logged signals of the last step, c.signals[...] (WB_SIGNALS_SIZE: array
 * length, at least 1). */
#define WB_NS ${NS}
${SIGNAL_MACROS}
#define WB_SIGNALS_SIZE (WB_NS > 0 ? WB_NS : 1)

/* Status codes of wb_controller_init. */
#define WB_OK 0                    /* initialised, ready to step */
#define WB_ERR_STORAGE (-1)        /* ring storage NULL or shorter than WB_RING_SIZE */
#define WB_ERR_CONTROLLER (-2)     /* the controller pointer is NULL */

typedef struct {
  wb_delay_line line;       /* commands u_{k-d} ... u_{k-1} in the caller's storage and their
                               running sum; line.ring is NULL if wb_controller_init failed. */
  size_t capacity;          /* elements of the storage (>= WB_RING_SIZE once initialised) */
  wb_ctrl_real memory[WB_MEMORY_SIZE];   /* the law's memory m for this period */
  wb_ctrl_real signals[WB_SIGNALS_SIZE]; /* logged signals of the last step (0 before) */
} wb_controller;

/* Empty delay line (no command before t = 0), memory = WB_INITIAL_MEMORY, signals 0.
 * ring: storage of ring_length elements (at least WB_RING_SIZE; the first WB_RING_SIZE
 * are used), owned by the caller, which must stay valid and not be used otherwise while
 * the controller runs. Returns WB_OK (0), WB_ERR_STORAGE if ring is NULL or
 * ring_length < WB_RING_SIZE, or WB_ERR_CONTROLLER if c is NULL. On WB_ERR_STORAGE the
 * controller is left not ready (c->line.ring = NULL): wb_controller_step then commands 0
 * and writes nothing but *u_arriving. */
int wb_controller_init(wb_controller* c, wb_ctrl_real* ring, size_t ring_length);

/* One control period. x: the measured state (WB_STATE_* above); ref: (x1r, x1r_dot,
 * x1r_ddot) [m, m/s, m/s^2], the sprung-mass reference and its derivatives. Returns the
 * command u(t) [N] to send now. If u_arriving is not NULL it receives the command the
 * actuator delivers during this period, u(t - tau) (the oldest in the ring; for
 * simulation and logging). The law reads the window integral
 * I = WB_CONTROL_PERIOD * (u_{k-d} + ... + u_{k-1}), that arriving command and its memory;
 * its memory update takes effect for the next call, its signals are in c->signals.
 * Indexes only ring[0] .. ring[WB_RING_SIZE - 1] of the storage given to
 * wb_controller_init. On a controller that is not ready (init failed, or a zeroed struct
 * never initialised) it returns 0, sets *u_arriving = 0 and changes nothing. */
wb_ctrl_real wb_controller_step(wb_controller* c, const wb_ctrl_real x[WB_NX],
                                const wb_ctrl_real ref[3], wb_ctrl_real* u_arriving);

#endif
