/* The SoC around the CPU (soc/soc.py): where the peripheral sits and the SoC's own
 * registers. The CPU cores have no bus-error input: the SoC answers an access that ends
 * in ERR as a normal one and sets a latch, which soc_bus_error() reads and clears. */
#ifndef SOC_H
#define SOC_H

#include <stdint.h>

#define DTOA_BASE      0x40000000u
#define SOC_BASE       0x80000000u
#define SOC_UART_TX    (SOC_BASE + 0x0u)   /* write: send the low byte; read: bit 0 = busy */
#define SOC_BUS_ERROR  (SOC_BASE + 0x4u)   /* read: bit 0 = an access ended in ERR since the last read (clears) */
#define SOC_LEDS       (SOC_BASE + 0x8u)   /* write: the status LEDs, bit per LED */

static inline int soc_bus_error(void)
{
    return *(volatile uint32_t *)SOC_BUS_ERROR & 1;
}

static inline void soc_leds(uint32_t value)
{
    *(volatile uint32_t *)SOC_LEDS = value;
}

static inline void uart_putc(char c)
{
    while (*(volatile uint32_t *)SOC_UART_TX & 1)
        ;
    *(volatile uint32_t *)SOC_UART_TX = (uint8_t)c;
}

#endif /* SOC_H */
