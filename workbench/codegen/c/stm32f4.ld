/* Linker script of the firmware image for an STM32F407VG (Cortex-M4F; 1 MB flash at
 * 0x08000000, 128 kB SRAM at 0x20000000; suspension workbench template,
 * workbench/codegen/c/stm32f4.ld). Another part of the family: change the two lengths
 * (and FLASH's origin if a bootloader comes first). */
ENTRY(wb_reset_handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}

/* The main stack, at the top of RAM; the image fails to link if RAM cannot hold it. */
wb_stack_size = 4K;
wb_stack_top = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
  .text : { *(.text*) *(.rodata*) . = ALIGN(4); } > FLASH
  .ARM.exidx : { *(.ARM.exidx*) } > FLASH
  wb_data_load = LOADADDR(.data);
  .data : { . = ALIGN(4); wb_data_start = .; *(.data*) . = ALIGN(4); wb_data_end = .; } > RAM AT > FLASH
  .bss (NOLOAD) : { . = ALIGN(4); wb_bss_start = .; *(.bss*) *(COMMON) . = ALIGN(4); wb_bss_end = .; } > RAM
  ASSERT(wb_bss_end + wb_stack_size <= wb_stack_top, "RAM cannot hold the data, the bss and the stack")
}
