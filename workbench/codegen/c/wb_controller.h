/* Embedded controller: ${CONTROLLER_LABEL} (${CONTROLLER_NAME}), for ${PLANT_LABEL}
 * (${PLANT_NAME}); ${PRECISION} precision.
 *
 * Template of the suspension workbench (workbench/codegen/c/wb_controller.h), filled in by
 * `workbench codegen` from one closed loop. The law (command, memory increment and logged
 * signals) is generated from its symbolic form as one function, ${CONTROL_FUNCTION}
 * (wb_control_gen.c); this wrapper keeps the law's memory (accumulated compensated, so
 * that increments below half an ulp are not lost in float), its last signals, the delay
 * line (wb_delay_line.h, the same C delay line as the workbench's simulation loop, here
 * compensated and re-summed once per revolution), the input checks, the command limits
 * and a status per step. The ring of the commands still in flight, WB_RING_SIZE elements
 * sized at generation time from tau and the control period, lives in memory the caller
 * provides. No allocation, no static state: any number of controllers can run side by
 * side, each with its own struct and storage (reentrant per instance; one instance must
 * not be stepped from two contexts at once).
 *
 * Memory: sizeof(wb_controller) plus WB_RING_BYTES = WB_RING_SIZE * sizeof(wb_ctrl_real)
 * bytes of ring storage, here ${RING_BYTES} bytes. The package generator caps the delay
 * line at WB_MAX_DELAY_STEPS control periods; a longer delay is refused at generation.
 *
 * Timing: call wb_controller_step exactly once every WB_CONTROL_PERIOD seconds, with the
 * state sampled at the start of the period, and send its command at once; the law's
 * window integral and its memory update assume that period (jitter shows as an error of
 * the same order in the delay compensation). The work per step is constant (no loop
 * over the ring). Overruns and catch-up:
 *  - a period in which the step could not run (an overrun) is recorded by one
 *    wb_controller_missed per period: the actuator held the last command, and the delay
 *    line must hold it too, else every later command is compared with the wrong
 *    arrivals. Missed periods count as faulty periods: after more than
 *    limits.hold_periods missed or faulty periods in a row, wb_controller_missed
 *    returns WB_STATUS_SAFE_COMMAND (the controller cannot change the command while it is
 *    not called: put the actuator in its safe state), and a faulty step then commands the
 *    safe command; the next good step resumes the law;
 *  - never call wb_controller_step twice in one period (to catch up after an overrun):
 *    each call advances the delay line by one period, so the window integral and the
 *    arrivals would belong to a shorter time. Report the lost period with
 *    wb_controller_missed and step once in the current one.
 * wb_controller_init and wb_controller_reset write the whole ring (O(WB_RING_SIZE)): call
 * them at start-up or from the main loop with the control interrupt masked, not from the
 * control interrupt itself.
 *
 * Stack: the stack per step reported by `workbench codegen --target cortex-m4f` (and the
 * package's README) is that of the call, wb_controller_step and what it calls. Stepping
 * from an interrupt adds the exception frame the Cortex-M4F pushes on entry: 32 bytes,
 * 104 bytes with the FP context (lazy stacking, FPCCR.LSPEN: reserved on entry, written
 * when the handler first uses the FPU, which the float law does).
 *
 * Usage:
 *   static wb_ctrl_real ring[WB_RING_SIZE];
 *   static wb_controller c;
 *   wb_controller_limits limits = wb_controller_default_limits(); (the actuator rating)
 *   limits.x_abs_max[WB_STATE_...] = ...;   (the sensors' ranges: see Limits below)
 *   if (wb_controller_init(&c, ring, WB_RING_SIZE, &limits) != WB_OK) { ... }
 *   every WB_CONTROL_PERIOD seconds:
 *     status = wb_controller_step(&c, x, ref, &u, NULL);   (status < 0: u is 0)
 *
 * Limits. The command is always limited: wb_controller_init refuses NULL limits and
 * limits that are not finite. The defaults (wb_controller_default_limits) are the
 * actuator rating the plant declares, WB_RATED_FORCE and WB_RATED_FORCE_RATE (a
 * largest change per period of WB_RATED_FORCE_RATE * WB_CONTROL_PERIOD), and hold
 * WB_DEFAULT_HOLD_PERIODS faulty periods before the safe command. A measurement is
 * implausible when |x[i]| > limits.x_abs_max[i] (the sensor's range) or it changed by
 * more than limits.x_step_max[i] per period since the last plausible one (the fastest
 * the state can move): the step then treats it as an invalid input
 * (WB_STATUS_INPUT_IMPLAUSIBLE). The defaults check finiteness only (x_abs_max the
 * largest finite value, x_step_max HUGE_VAL): only the integrator knows the sensors; set
 * them. While the command is
 * clipped (saturation or rate limit) or the period is faulty, the law's memory (the
 * adaptation, e.g. theta_hat) is frozen: it would otherwise adapt to a force the
 * actuator never delivered (wind-up). The limits change at run time with
 * wb_controller_set_limits (checked the same way), from the context that steps.
 *
 * Floating point: the sources pin the contraction of a*b+c into fused multiply-adds off
 * (GCC: #pragma GCC optimize, clang: #pragma clang fp contract), so that the numbers do
 * not depend on -ffp-contract, -march or -std: the same on every target and with the
 * compilers' default flags as in the verified build.
 *
 * Concurrency: c->signals, c->memory and c->last_command are written by wb_controller_step
 * one value at a time. Read them from the context that steps, or copy them there (a
 * reader in another interrupt or thread can see half of a step's values).
 *
 * The exported symbols end in the precision and the package's configuration id
 * (WB_SYMBOL_SUFFIX, e.g. wb_controller_step_${SYMBOL}): this header links only with the
 * objects of this very package. Every external symbol, type, macro and include guard
 * starts with the package's prefix (workbench codegen --prefix, here ${PREFIX}):
 * packages of other prefixes live side by side in one program, even in one file.
 */
#ifndef WB_CONTROLLER_H
#define WB_CONTROLLER_H

#include <float.h>
#include <stddef.h>

#include "wb_precision.h"

/* The package's copy of the delay line: in wb_ctrl_real whichever header comes first. */
#include "wb_delay_line.h"
#ifndef WB_DELAY_LINE_PACKAGED
#error "another wb_delay_line.h (of another real type?) was included before this package's: include the package's copy"
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* The functions' symbols carry the precision and the configuration id: an application
 * built against another package's header (another precision, or other sizes and so
 * another struct layout) does not link with this package's objects. */
#define wb_controller_init wb_controller_init_${SYMBOL}
#define wb_controller_reset wb_controller_reset_${SYMBOL}
#define wb_controller_step wb_controller_step_${SYMBOL}
#define wb_controller_missed wb_controller_missed_${SYMBOL}
#define wb_controller_default_limits wb_controller_default_limits_${SYMBOL}
#define wb_controller_set_limits wb_controller_set_limits_${SYMBOL}

/* Generated for: ${CONFIGURATION} */
#define WB_CONTROL_PERIOD ${CONTROL_PERIOD} /* s */
#define WB_DELAY_STEPS ${DELAY_STEPS}       /* tau / control period */
#define WB_MAX_DELAY_STEPS ${MAX_DELAY_STEPS} /* cap of the generator on WB_DELAY_STEPS */
/* Elements of ring storage wb_controller_init needs (at least 1, also without delay). */
#define WB_RING_SIZE ((WB_DELAY_STEPS > 0) ? WB_DELAY_STEPS : 1)
/* Bytes of ring storage, WB_RING_SIZE * sizeof(wb_ctrl_real). */
#define WB_RING_BYTES (WB_RING_SIZE * sizeof(wb_ctrl_real))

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
#define WB_MEMORY_SIZE ((WB_NM > 0) ? WB_NM : 1)
#define WB_INITIAL_MEMORY ${INITIAL_MEMORY}
/* The interval the law keeps each memory value in (its projection, e.g. theta_min <=
 * theta_hat <= theta_max; -FLT_MAX/FLT_MAX or -DBL_MAX/DBL_MAX: none): wb_controller_reset
 * refuses a value outside, one the law never produces. */
#define WB_MEMORY_MIN ${MEMORY_MIN}
#define WB_MEMORY_MAX ${MEMORY_MAX}

/* The law's logged signals of the last step, c.signals[...] (WB_SIGNALS_SIZE: array
 * length, at least 1). */
#define WB_NS ${NS}
${SIGNAL_MACROS}
#define WB_SIGNALS_SIZE ((WB_NS > 0) ? WB_NS : 1)

/* Errors (negative): nothing was done; a step reports the command 0. */
#define WB_OK 0                    /* done, nothing to report */
#define WB_ERR_STORAGE (-1)        /* ring storage NULL or shorter than WB_RING_SIZE */
#define WB_ERR_CONTROLLER (-2)     /* the controller pointer is NULL */
#define WB_ERR_LIMITS (-3)         /* limits NULL; u_min, u_max or rate_max not finite;
                                      u_min > u_max; rate_max <= 0; hold_periods above
                                      WB_MAX_HOLD_PERIODS; an x_abs_max not finite or
                                      <= 0; an x_step_max NaN or <= 0 */
#define WB_ERR_NOT_READY (-4)      /* not initialised, or its state is corrupt (ring index) */
#define WB_ERR_ARGUMENT (-5)       /* a NULL x, ref or u; reset: a value not finite, a
                                      memory outside WB_MEMORY_MIN..MAX, u_in_flight
                                      outside [u_min, u_max] or too large for the ring's
                                      sum (WB_RING_SIZE * |u_in_flight| overflows) */
/* Flags of a step (positive, or-ed): the command was still computed and sent. */
#define WB_STATUS_INPUT_INVALID 1  /* x or ref not finite: the law was not evaluated, its
                                      memory and signals kept; the last command held */
#define WB_STATUS_LAW_FAULT 2      /* the law failed or gave a non-finite value: the
                                      same as an invalid input */
#define WB_STATUS_SAFE_COMMAND 4   /* more than limits.hold_periods faulty (or missed)
                                      periods in a row: the command goes to the safe
                                      command, 0 or the limit nearest to it (through the
                                      rate limit and the saturation) */
#define WB_STATUS_SATURATED 8      /* the command was clipped to [u_min, u_max] */
#define WB_STATUS_RATE_LIMITED 16  /* the command's change was clipped to rate_max */
#define WB_STATUS_INPUT_IMPLAUSIBLE 32 /* x outside limits.x_abs_max, or changed faster
                                      than limits.x_step_max: as an invalid input */
/* (SATURATED or RATE_LIMITED, or a faulty period: the law's memory was not updated.) */

/* Limits of the command sent (and stored in the delay line: the window integral is that
 * of the commands actually sent) and of the plausible measurements (see Limits above). */
typedef struct {
  wb_ctrl_real u_min;      /* lowest command [N], finite */
  wb_ctrl_real u_max;      /* highest command [N], finite, >= u_min */
  wb_ctrl_real rate_max;   /* largest change of the command per period [N], finite, > 0 */
  unsigned int hold_periods; /* faulty or missed periods in a row with the last command
                                held before the safe command; <= WB_MAX_HOLD_PERIODS */
  wb_ctrl_real x_abs_max[WB_NX];  /* plausible |x[i]|, finite (FLT_MAX or DBL_MAX: any
                                     finite value) */
  wb_ctrl_real x_step_max[WB_NX]; /* plausible change of x[i] per period (HUGE_VAL: any) */
} wb_controller_limits;

/* The actuator rating the plant declares: the default command limits. */
#define WB_RATED_FORCE ${RATED_FORCE}           /* N */
#define WB_RATED_FORCE_RATE ${RATED_FORCE_RATE} /* N/s */
#define WB_DEFAULT_HOLD_PERIODS 10u
/* The longest hold: one second of control periods (an actuator holding a stale force
 * longer is not held, it is uncontrolled); more is refused (WB_ERR_LIMITS). */
#define WB_MAX_HOLD_PERIODS ${MAX_HOLD_PERIODS}u

typedef struct {
  wb_delay_line line;       /* commands u_{k-d} ... u_{k-1} in the caller's storage and their
                               running sum */
  wb_controller_limits limits;
  wb_ctrl_real last_state[WB_NX];        /* the last plausible measurement */
  unsigned int state_age;                /* periods since it (0: none yet) */
  wb_ctrl_real memory[WB_MEMORY_SIZE];   /* the law's memory m for this period */
  wb_ctrl_real memory_error[WB_MEMORY_SIZE]; /* what the memory lost to rounding, negated
                                                (Kahan): the memory is memory - memory_error */
  wb_ctrl_real signals[WB_SIGNALS_SIZE]; /* logged signals of the last good step (0 before) */
  wb_ctrl_real last_command;             /* the command sent last (the warm start before) */
  unsigned int faulty_periods;           /* faulty periods in a row */
  unsigned int ready;                    /* WB_READY or WB_READY_RATES once initialised */
} wb_controller;

#define WB_READY 0x57424331u
#define WB_READY_RATES 0x57424332u /* ready, and a rate of the measurements is limited */

/* The default limits: the command within +-WB_RATED_FORCE, its change per period within
 * WB_RATED_FORCE_RATE * WB_CONTROL_PERIOD, hold WB_DEFAULT_HOLD_PERIODS periods, every
 * finite measurement plausible. */
wb_controller_limits wb_controller_default_limits(void);

/* Initialise: checks the storage and the limits (required: see Limits above), then
 * wb_controller_reset(c, NULL, u0), u0 the safe command: 0, or the limit nearest to it
 * if 0 is outside [u_min, u_max]. ring: storage of ring_length elements (at least
 * WB_RING_SIZE; the first WB_RING_SIZE are used), owned by the caller, valid and not used
 * otherwise while the controller runs. Returns WB_OK, WB_ERR_CONTROLLER (c NULL),
 * WB_ERR_STORAGE or WB_ERR_LIMITS; on an error the controller is not ready (every step
 * then returns WB_ERR_NOT_READY and commands 0). */
int wb_controller_init(wb_controller* c, wb_ctrl_real* ring, size_t ring_length,
                       const wb_controller_limits* limits);

/* Restart on the same storage and limits: memory = memory[0..WB_NM-1] (NULL: the
 * WB_INITIAL_MEMORY, e.g. theta_hat(0)), every command in flight = u_in_flight (a warm
 * start: the force the actuator holds now; 0 for a cold start), the last command
 * u_in_flight, signals 0. Returns WB_OK, WB_ERR_CONTROLLER, WB_ERR_NOT_READY, or
 * WB_ERR_ARGUMENT (nothing changed): a value not finite, a memory value outside
 * [WB_MEMORY_MIN, WB_MEMORY_MAX] (e.g. theta_hat 0 or negative), u_in_flight outside
 * [limits.u_min, limits.u_max], or WB_RING_SIZE * |u_in_flight| not finite. Writes the
 * whole ring: O(WB_RING_SIZE), not for the control interrupt. */
int wb_controller_reset(wb_controller* c, const wb_ctrl_real* memory,
                        wb_ctrl_real u_in_flight);

/* One control period. x: the measured state (WB_STATE_* above); ref: (x1r, x1r_dot,
 * x1r_ddot) [m, m/s, m/s^2], the sprung-mass reference and its derivatives. *u receives
 * the command u(t) [N] to send now; u_arriving (may be NULL) the command the actuator
 * delivers during this period, u(t - tau) (the oldest in the ring). The law reads the
 * window integral I = WB_CONTROL_PERIOD * (u_{k-d} + ... + u_{k-1}), that arriving
 * command and its memory; its memory update takes effect for the next call, its signals
 * are in c->signals. Returns WB_OK, an or of WB_STATUS_* flags (> 0: the command is still
 * valid, see above), or a negative WB_ERR_* (*u = 0, *u_arriving = 0, nothing changed).
 * Indexes only ring[0] .. ring[WB_RING_SIZE - 1]; constant work per call. */
int wb_controller_step(wb_controller* c, const wb_ctrl_real x[WB_NX],
                       const wb_ctrl_real ref[3], wb_ctrl_real* u,
                       wb_ctrl_real* u_arriving);

/* A period passed without a step (an overrun): the last command was held by the
 * actuator, so it enters the delay line again; the memory is kept. Counts as a faulty
 * period (see Timing above). Returns WB_OK, WB_STATUS_SAFE_COMMAND (more than
 * limits.hold_periods faulty or missed periods in a row: the actuator has held the last
 * command too long; the next faulty step commands 0), WB_ERR_CONTROLLER or
 * WB_ERR_NOT_READY. */
int wb_controller_missed(wb_controller* c);

/* New limits, checked as wb_controller_init checks them (nothing changed on an error):
 * the next step limits its command with them (a last command outside the new
 * [u_min, u_max] is clipped at once: the saturation acts after the rate limit). Call it
 * from the context that steps (or with it masked). Returns WB_OK, WB_ERR_CONTROLLER,
 * WB_ERR_NOT_READY or WB_ERR_LIMITS. */
int wb_controller_set_limits(wb_controller* c, const wb_controller_limits* limits);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* WB_CONTROLLER_H */
