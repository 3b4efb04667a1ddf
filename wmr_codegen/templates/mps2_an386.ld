/* Linker script of the PIL target: QEMU's mps2-an386 (Cortex-M4F). Written by wmr-codegen.
 * Code RAM at 0x0 holds the vectors, code and constants; data RAM at 0x20000000 holds
 * .data, .bss and the stack, which grows down from the top. */
MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    DATA (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
ENTRY(Reset_Handler)
SECTIONS
{
    .text : { KEEP(*(.vectors)) *(.text*) *(.rodata*) . = ALIGN(4); } > CODE
    .ARM.exidx : { *(.ARM.exidx*) } > CODE
    .data : { __data_start__ = .; *(.data*) . = ALIGN(4); __data_end__ = .; } > DATA AT > CODE
    __data_load__ = LOADADDR(.data);
    .bss (NOLOAD) : { __bss_start__ = .; *(.bss*) *(COMMON) . = ALIGN(4); __bss_end__ = .; } > DATA
    end = .;
    __end__ = .;
    __stack_top__ = ORIGIN(DATA) + LENGTH(DATA);
}
