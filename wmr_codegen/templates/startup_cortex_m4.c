/* Startup of the PIL target (Cortex-M4F on QEMU's mps2-an386). Written by wmr-codegen.
 * Copies .data, zeroes .bss, enables the FPU, calls main and reports its return value
 * to the host through semihosting. No C library start-up code (and so no heap) is used. */
#include <stdint.h>

extern uint32_t __data_load__, __data_start__, __data_end__, __bss_start__, __bss_end__, __stack_top__;
int main(void);
void Reset_Handler(void);
void Fault_Handler(void);
void wmr_pil_exit(int code);

__attribute__((section(".vectors"), used)) static const uintptr_t vectors[16] = {
    (uintptr_t)&__stack_top__, (uintptr_t)Reset_Handler,
    (uintptr_t)Fault_Handler, (uintptr_t)Fault_Handler, (uintptr_t)Fault_Handler,
    (uintptr_t)Fault_Handler, (uintptr_t)Fault_Handler, 0, 0, 0, 0,
    (uintptr_t)Fault_Handler, (uintptr_t)Fault_Handler, 0,
    (uintptr_t)Fault_Handler, (uintptr_t)Fault_Handler,
};

void Fault_Handler(void) {
    wmr_pil_exit(3); /* a fault ends the run with status 3: the host reports it */
}

void Reset_Handler(void) {
    uint32_t* src = &__data_load__;
    uint32_t* dst;
    for (dst = &__data_start__; dst < &__data_end__;) {
        *dst++ = *src++;
    }
    for (dst = &__bss_start__; dst < &__bss_end__;) {
        *dst++ = 0u;
    }
    /* CPACR: full access to the coprocessors CP10 and CP11, the single-precision FPU. */
    *(volatile uint32_t*)0xE000ED88u |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    wmr_pil_exit(main());
}
