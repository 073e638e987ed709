/* The generated law around its memory, the delay line, the input checks and the command
 * limits (see wb_controller.h). */
${FP_PRAGMAS}
#include "wb_controller.h"

#include <math.h>

#include "wb_control_gen.h"

/* The law is called without work arrays (NULL): it must need none. */
#if (${CONTROL_FUNCTION}_SZ_IW != 0) || (${CONTROL_FUNCTION}_SZ_W != 0)
#error "the generated law needs work arrays: the wrapper passes none"
#endif

#if ${IS_FLOAT}
#define WB_HUGE HUGE_VALF
#define WB_REAL_MAX FLT_MAX
#define WB_FABS fabsf
#else
#define WB_HUGE HUGE_VAL
#define WB_REAL_MAX DBL_MAX
#define WB_FABS fabs
#endif

/* Ready: initialised, on storage of at least WB_RING_SIZE elements, the ring index in
 * range (a corrupted struct is refused rather than indexed). */
static int wb_ready(const wb_controller* c) {
  return ((c->ready == WB_READY) || (c->ready == WB_READY_RATES)) && (c->line.ring != NULL)
         && (c->line.size == (size_t)WB_DELAY_STEPS) && (wb_delay_line_valid(&c->line) != 0);
}

static int wb_all_finite(const wb_ctrl_real* v, int n) {
  int i;
  for (i = 0; i < n; ++i) {
    if (isfinite(v[i]) == 0) {
      return 0;
    }
  }
  return 1;
}

/* The sum of the law's outputs: one finiteness test of them all (a non-finite value, or
 * values that overflow, which are no command, memory or signal). */
static wb_ctrl_real wb_outputs_sum(wb_ctrl_real u, const wb_ctrl_real* increment,
                                   const wb_ctrl_real* signals) {
  wb_ctrl_real sum = u;
  int i;
  for (i = 0; i < WB_NM; ++i) {
    sum += increment[i];
  }
  for (i = 0; i < WB_NS; ++i) {
    sum += signals[i];
  }
  return sum;
}

static int wb_limits_valid(const wb_controller_limits* limits) {
  int i;
  /* written so that a NaN fails every test */
  if (!((isfinite(limits->u_min) != 0) && (isfinite(limits->u_max) != 0)
        && (isfinite(limits->rate_max) != 0) && (limits->u_min <= limits->u_max)
        && (limits->rate_max > 0.0) && (limits->hold_periods <= WB_MAX_HOLD_PERIODS))) {
    return 0;
  }
  for (i = 0; i < WB_NX; ++i) {
    if (!((limits->x_abs_max[i] > 0.0) && (limits->x_abs_max[i] <= WB_REAL_MAX)
          && (limits->x_step_max[i] > 0.0))) {
      return 0;
    }
  }
  return 1;
}

/* Limits copied field by field (a struct assignment of this size is a memcpy call on
 * some targets: no C library call but math.h's); the readiness mark says whether a rate
 * of the measurements is limited (the rate check, and the last plausible state it needs,
 * cost nothing without). */
static unsigned int wb_take_limits(wb_controller* c, const wb_controller_limits* from) {
  unsigned int mark = WB_READY;
  int i;
  c->limits.u_min = from->u_min;
  c->limits.u_max = from->u_max;
  c->limits.rate_max = from->rate_max;
  c->limits.hold_periods = from->hold_periods;
  for (i = 0; i < WB_NX; ++i) {
    c->limits.x_abs_max[i] = from->x_abs_max[i];
    c->limits.x_step_max[i] = from->x_step_max[i];
    if (from->x_step_max[i] < WB_HUGE) {
      mark = WB_READY_RATES;
    }
  }
  return mark;
}

/* One more period without a plausible measurement (a step, or a missed period): after
 * more than WB_MAX_HOLD_PERIODS the last one says nothing of the state's rate any more
 * (0: none). */
static void wb_age_state(wb_controller* c) {
  if (c->state_age > 0u) {
    c->state_age = (c->state_age <= WB_MAX_HOLD_PERIODS) ? (c->state_age + 1u) : 0u;
  }
}

/* 0 if x is plausible: within the ranges (|x[i]| <= x_abs_max[i] <= the largest finite
 * value: also the test of finiteness), and within the rate of its last plausible value
 * (x_step_max per period since then; none before the first); else the status flag. */
static int wb_implausible(const wb_controller* c, const wb_ctrl_real x[WB_NX]) {
  int i;
  for (i = 0; i < WB_NX; ++i) {
    if (!(WB_FABS(x[i]) <= c->limits.x_abs_max[i])) {
      return (wb_all_finite(x, WB_NX) != 0) ? WB_STATUS_INPUT_IMPLAUSIBLE
                                            : WB_STATUS_INPUT_INVALID;
    }
  }
  if (c->state_age > 0u) {
    const wb_ctrl_real age = (wb_ctrl_real)c->state_age;
    for (i = 0; i < WB_NX; ++i) {
      if (!(WB_FABS(x[i] - c->last_state[i]) <= (c->limits.x_step_max[i] * age))) {
        return WB_STATUS_INPUT_IMPLAUSIBLE;
      }
    }
  }
  return 0;
}

/* The safe command: 0, or the limit nearest to it. */
static wb_ctrl_real wb_safe_command(const wb_controller_limits* limits) {
  wb_ctrl_real u = 0.0;
  if (limits->u_min > 0.0) {
    u = limits->u_min;
  } else if (limits->u_max < 0.0) {
    u = limits->u_max;
  } else {
    /* 0 is within the limits */
  }
  return u;
}

wb_controller_limits wb_controller_default_limits(void) {
  wb_controller_limits limits;
  int i;
  limits.u_min = -WB_RATED_FORCE;
  limits.u_max = WB_RATED_FORCE;
  limits.rate_max = WB_RATED_FORCE_RATE * WB_CONTROL_PERIOD;
  limits.hold_periods = WB_DEFAULT_HOLD_PERIODS;
  for (i = 0; i < WB_NX; ++i) {
    limits.x_abs_max[i] = WB_REAL_MAX; /* every finite value */
    limits.x_step_max[i] = WB_HUGE;
  }
  return limits;
}

int wb_controller_init(wb_controller* c, wb_ctrl_real* ring, size_t ring_length,
                       const wb_controller_limits* limits) {
  if (c == NULL) {
    return WB_ERR_CONTROLLER;
  }
  c->ready = 0u; /* not ready until every check passed */
  c->line.ring = NULL;
  c->line.size = 0u;
  c->line.head = 0u;
  if ((ring == NULL) || (ring_length < (size_t)WB_RING_SIZE)) {
    return WB_ERR_STORAGE;
  }
  if ((limits == NULL) || (wb_limits_valid(limits) == 0)) {
    return WB_ERR_LIMITS;
  }
  c->ready = wb_take_limits(c, limits);
  wb_delay_line_init(&c->line, ring, (size_t)WB_DELAY_STEPS);
  return wb_controller_reset(c, NULL, wb_safe_command(&c->limits));
}

int wb_controller_reset(wb_controller* c, const wb_ctrl_real* memory,
                        wb_ctrl_real u_in_flight) {
  const wb_ctrl_real initial[WB_MEMORY_SIZE] = WB_INITIAL_MEMORY;
  const wb_ctrl_real low[WB_MEMORY_SIZE] = WB_MEMORY_MIN;
  const wb_ctrl_real high[WB_MEMORY_SIZE] = WB_MEMORY_MAX;
  const wb_ctrl_real ring_size = (wb_ctrl_real)WB_RING_SIZE;
  int i;
  if (c == NULL) {
    return WB_ERR_CONTROLLER;
  }
  if (wb_ready(c) == 0) {
    return WB_ERR_NOT_READY;
  }
  /* every test written so that a NaN fails it */
  if (!((u_in_flight >= c->limits.u_min) && (u_in_flight <= c->limits.u_max))
      || (isfinite(ring_size * u_in_flight) == 0)) {
    return WB_ERR_ARGUMENT; /* (a warm start the rate limit would not allow, or a sum
                               of the ring that overflows) */
  }
  if (memory != NULL) {
    for (i = 0; i < WB_NM; ++i) {
      if (!((isfinite(memory[i]) != 0) && (memory[i] >= low[i]) && (memory[i] <= high[i]))) {
        return WB_ERR_ARGUMENT; /* a value the law never produces (theta_hat <= 0, ...) */
      }
    }
  }
  for (i = 0; i < WB_MEMORY_SIZE; ++i) {
    c->memory[i] = ((memory != NULL) && (i < WB_NM)) ? memory[i] : initial[i];
    c->memory_error[i] = 0.0;
  }
  for (i = 0; i < WB_SIGNALS_SIZE; ++i) {
    c->signals[i] = 0.0;
  }
  wb_delay_line_fill(&c->line, u_in_flight);
  c->last_command = u_in_flight;
  c->faulty_periods = 0u;
  for (i = 0; i < WB_NX; ++i) {
    c->last_state[i] = 0.0;
  }
  c->state_age = 0u;
  return WB_OK;
}

int wb_controller_set_limits(wb_controller* c, const wb_controller_limits* limits) {
  if (c == NULL) {
    return WB_ERR_CONTROLLER;
  }
  if (wb_ready(c) == 0) {
    return WB_ERR_NOT_READY;
  }
  if ((limits == NULL) || (wb_limits_valid(limits) == 0)) {
    return WB_ERR_LIMITS;
  }
  c->ready = wb_take_limits(c, limits);
  c->state_age = 0u; /* a rate limit set now has no plausible measurement to start from */
  return WB_OK;
}

/* The command sent: the wanted one, rate-limited from the last, then saturated. */
static wb_ctrl_real wb_limit(const wb_controller* c, wb_ctrl_real wanted, int* status) {
  const wb_controller_limits* limits = &c->limits;
  wb_ctrl_real u = wanted;
  if (u > (c->last_command + limits->rate_max)) {
    u = c->last_command + limits->rate_max;
    *status |= WB_STATUS_RATE_LIMITED;
  } else if (u < (c->last_command - limits->rate_max)) {
    u = c->last_command - limits->rate_max;
    *status |= WB_STATUS_RATE_LIMITED;
  } else {
    /* within the rate limit */
  }
  if (u > limits->u_max) {
    u = limits->u_max;
    *status |= WB_STATUS_SATURATED;
  } else if (u < limits->u_min) {
    u = limits->u_min;
    *status |= WB_STATUS_SATURATED;
  } else {
    /* within [u_min, u_max] */
  }
  return u;
}

int wb_controller_step(wb_controller* c, const wb_ctrl_real x[WB_NX],
                       const wb_ctrl_real ref[3], wb_ctrl_real* u,
                       wb_ctrl_real* u_arriving) {
  wb_ctrl_real integral;
  wb_ctrl_real arriving;
  wb_ctrl_real wanted = 0.0;
  wb_ctrl_real sent;
  wb_ctrl_real increment[WB_MEMORY_SIZE];
  wb_ctrl_real signals[WB_SIGNALS_SIZE];
  int i;
  int accepted = 0;
  int status = WB_OK;
  if (c == NULL) {
    status = WB_ERR_CONTROLLER;
  } else if (wb_ready(c) == 0) {
    status = WB_ERR_NOT_READY;
  } else if ((x == NULL) || (ref == NULL) || (u == NULL)) {
    status = WB_ERR_ARGUMENT;
  } else {
    /* a step */
  }
  if (status != WB_OK) { /* nothing done: the command 0 (where there is a place for it) */
    if (u != NULL) {
      *u = 0.0;
    }
    if (u_arriving != NULL) {
      *u_arriving = 0.0;
    }
    return status;
  }
  /* The same order as the simulation loop: I and u_{k-d} before the law, then the
   * exchange; the memory update after the law (which still reads the memory). */
  integral = WB_CONTROL_PERIOD * c->line.in_flight;
  arriving = wb_delay_line_oldest(&c->line);
  status = wb_implausible(c, x);
  /* one test of the reference's sum: a non-finite value, or values that overflow (no
   * reference of a suspension) */
  if ((status == 0) && (isfinite((ref[0] + ref[1]) + ref[2]) == 0)) {
    status = WB_STATUS_INPUT_INVALID;
  }
  if (status == 0) {
    const wb_ctrl_real* arg[${CONTROL_FUNCTION}_SZ_ARG];
    wb_ctrl_real* res[${CONTROL_FUNCTION}_SZ_RES];
    accepted = 1;
    arg[0] = x;
    arg[1] = ref;
    arg[2] = &integral;
    arg[3] = &arriving;
    arg[4] = c->memory;
    res[0] = &wanted;
    res[1] = increment;
    res[2] = signals;
    for (i = 0; i < WB_MEMORY_SIZE; ++i) {
      increment[i] = 0.0;
    }
    for (i = 0; i < WB_SIGNALS_SIZE; ++i) {
      signals[i] = 0.0;
    }
    /* one test of every output: a sum of finite values that overflows is a fault too
     * (values near the largest float are no force, memory or signal) */
    if ((${CONTROL_FUNCTION}(arg, res, NULL, NULL, 0) != 0)
        || (isfinite(wb_outputs_sum(wanted, increment, signals)) == 0)) {
      status |= WB_STATUS_LAW_FAULT;
    }
  }
  /* the last plausible measurement, for the rate check (when a rate is limited) */
  if ((accepted != 0) && (c->ready == WB_READY_RATES)) {
    for (i = 0; i < WB_NX; ++i) {
      c->last_state[i] = x[i];
    }
    c->state_age = 1u;
  } else {
    wb_age_state(c);
  }
  if (status != 0) { /* a faulty period: hold the last command, then go to the safe one */
    c->faulty_periods = (c->faulty_periods < c->limits.hold_periods)
                        ? (c->faulty_periods + 1u) : (c->limits.hold_periods + 1u);
    if (c->faulty_periods > c->limits.hold_periods) {
      status |= WB_STATUS_SAFE_COMMAND;
    }
    wanted = ((status & WB_STATUS_SAFE_COMMAND) != 0) ? wb_safe_command(&c->limits)
                                                      : c->last_command;
  } else {
    c->faulty_periods = 0u;
    for (i = 0; i < WB_NS; ++i) {
      c->signals[i] = signals[i];
    }
  }
  sent = wb_limit(c, wanted, &status);
  if (isfinite(sent) == 0) { /* only with limits corrupted in the struct after init: never
                            send a non-finite command, hold the last one (always finite) */
    sent = c->last_command;
    status |= WB_STATUS_LAW_FAULT;
  }
  if (status == 0) {
    /* m += increment, compensated: in float an increment below half an ulp of m would
     * otherwise be lost at every step (the adaptation would stall). Not while the
     * command is clipped: the actuator does not deliver what the law assumes (the
     * adaptation would wind up). */
    for (i = 0; i < WB_NM; ++i) {
      wb_delay_line_add(&c->memory[i], &c->memory_error[i], increment[i]);
    }
  }
  arriving = wb_delay_line_exchange_compensated(&c->line, sent);
  c->last_command = sent;
  *u = sent;
  if (u_arriving != NULL) {
    *u_arriving = arriving;
  }
  return status;
}

int wb_controller_missed(wb_controller* c) {
  if (c == NULL) {
    return WB_ERR_CONTROLLER;
  }
  if (wb_ready(c) == 0) {
    return WB_ERR_NOT_READY;
  }
  (void)wb_delay_line_exchange_compensated(&c->line, c->last_command);
  wb_age_state(c); /* a period without a measurement: the rate allowed grows */
  /* a faulty period, as a step with an invalid input (the same count) */
  c->faulty_periods = (c->faulty_periods < c->limits.hold_periods)
                      ? (c->faulty_periods + 1u) : (c->limits.hold_periods + 1u);
  return (c->faulty_periods > c->limits.hold_periods) ? WB_STATUS_SAFE_COMMAND : WB_OK;
}
