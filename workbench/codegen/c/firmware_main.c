/* The controller in a firmware image for an STM32F407 (Cortex-M4F): the smallest one that
 * runs it, flashable at 0x08000000 (suspension workbench template,
 * workbench/codegen/c/firmware_main.c, linked with stm32f4.ld; `make firmware` builds
 * firmware/firmware.elf and firmware/firmware.bin).
 *
 * Generated for: ${CONFIGURATION}; ${PRECISION}.
 * At reset: .data copied from flash, .bss zeroed, the FPU enabled, then main. main
 * initialises the controller with its default limits (the actuator rating; set the
 * sensors' plausibility limits here) and starts SysTick at the control period from the
 * core clock, FIRMWARE_CORE_CLOCK_HZ (the 16 MHz internal oscillator after reset: with a
 * PLL, change it). Each SysTick interrupt is one control period: the state is read from
 * firmware_state, the command written to firmware_command (volatile globals standing for
 * the application's drivers), the status to firmware_status. The vector table holds the
 * 16 system exceptions; the part's peripheral interrupts are not used (none is enabled).
 * The sizes `workbench codegen --target cortex-m4f` reports are of this image.
 */
${FP_PRAGMAS}
#include <stdint.h>

#include "wb_controller.h"

#define FIRMWARE_CORE_CLOCK_HZ 16000000u
/* SysTick counts core clock cycles: the reload for one control period, which must fit its
 * 24 bits (a control period of at most 1.04 s at 16 MHz). */
#define FIRMWARE_CONTROL_PERIOD_NS ${CONTROL_PERIOD_NS}u /* WB_CONTROL_PERIOD, rounded */
/* (in 64 bits: clock times period overflows 32 bits above 268 us at 16 MHz) */
#define FIRMWARE_SYSTICK_RELOAD ((uint32_t)((uint64_t)FIRMWARE_CORE_CLOCK_HZ \
  * FIRMWARE_CONTROL_PERIOD_NS / 1000000000u - 1u))
#if FIRMWARE_CORE_CLOCK_HZ * FIRMWARE_CONTROL_PERIOD_NS / 1000000000 > 0x1000000
#error "the control period does not fit SysTick's 24 bits at this core clock"
#endif

#define FIRMWARE_SYST_CSR (*(volatile uint32_t*)0xE000E010u) /* SysTick control */
#define FIRMWARE_SYST_RVR (*(volatile uint32_t*)0xE000E014u) /* reload */
#define FIRMWARE_SYST_CVR (*(volatile uint32_t*)0xE000E018u) /* current value */
#define FIRMWARE_CPACR (*(volatile uint32_t*)0xE000ED88u)    /* coprocessor access */
#if defined(__ARM_ARCH)
#define FIRMWARE_BARRIER() __asm__ volatile("dsb\n\tisb")
#define FIRMWARE_SLEEP() __asm__ volatile("wfi")
#else /* a host build: a check of the source's warnings only, nothing to run */
#define FIRMWARE_BARRIER() ((void)0)
#define FIRMWARE_SLEEP() ((void)0)
#endif

static wb_ctrl_real firmware_ring[WB_RING_SIZE]; /* the delay line's storage */
static wb_controller firmware_controller;
volatile wb_ctrl_real firmware_state[WB_NX];     /* the sensors' driver writes here */
volatile wb_ctrl_real firmware_command;          /* the actuator's driver reads here */
volatile int firmware_status;

/* The linker script's symbols. */
extern uint32_t wb_data_load, wb_data_start, wb_data_end, wb_bss_start, wb_bss_end;
extern uint32_t wb_stack_top;

int main(void);
void wb_reset_handler(void);
void wb_fault_handler(void);
void wb_systick_handler(void);

/* One control period. */
void wb_systick_handler(void) {
  wb_ctrl_real x[WB_NX], ref[3] = {0, 0, 0}, u = 0;
  int i;
  for (i = 0; i < WB_NX; ++i) x[i] = firmware_state[i];
  firmware_status = wb_controller_step(&firmware_controller, x, ref, &u, 0);
  firmware_command = u;
}

/* A fault: stop here (a debugger shows where; a product resets and commands the safe
 * state). */
void wb_fault_handler(void) {
  for (;;) {}
}

void wb_reset_handler(void) {
  const uint32_t* from = &wb_data_load;
  uint32_t* to;
  for (to = &wb_data_start; to < &wb_data_end; ++to) *to = *from++;
  for (to = &wb_bss_start; to < &wb_bss_end; ++to) *to = 0;
  FIRMWARE_CPACR |= 0xFu << 20; /* CP10 and CP11: the FPU, before any float */
  FIRMWARE_BARRIER();
  (void)main();
  wb_fault_handler();
}

/* The Cortex-M4's system exceptions: the initial stack pointer, then the handlers. */
__attribute__((section(".isr_vector"), used))
static void (*const firmware_vectors[16])(void) = {
  (void (*)(void))(uintptr_t)&wb_stack_top,
  wb_reset_handler,
  wb_fault_handler, /* NMI */
  wb_fault_handler, /* HardFault */
  wb_fault_handler, /* MemManage */
  wb_fault_handler, /* BusFault */
  wb_fault_handler, /* UsageFault */
  0, 0, 0, 0,       /* reserved */
  wb_fault_handler, /* SVCall */
  wb_fault_handler, /* DebugMonitor */
  0,                /* reserved */
  wb_fault_handler, /* PendSV */
  wb_systick_handler,
};

int main(void) {
  /* the actuator rating's limits; set limits.x_abs_max and x_step_max to the sensors' */
  const wb_controller_limits limits = wb_controller_default_limits();
  if (wb_controller_init(&firmware_controller, firmware_ring, WB_RING_SIZE, &limits)
      != WB_OK) {
    return 1;
  }
  FIRMWARE_SYST_RVR = FIRMWARE_SYSTICK_RELOAD;
  FIRMWARE_SYST_CVR = 0;
  FIRMWARE_SYST_CSR = 7u; /* the core clock, the interrupt, enabled */
  for (;;) {
    FIRMWARE_SLEEP(); /* every period's work is in the interrupt */
  }
}
