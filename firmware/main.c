/* The firmware: boot the peripheral, write its settings, then read every record and say
 * on the UART what it read and the fix of each measure, one line each:
 *
 *   REC <seq>                        (a record read whole, complete or not)
 *   FIX <measure> <x_um> <y_um> <heading_cdeg> <read_cyc> <fix_cyc>
 *   NOFIX <measure>                  (a difference larger than the spacing allows)
 *   LOST <lost> <torn> <overflows>   (when records were lost: the firmware's counts, all
 *                                     and those overwritten while being read, and the
 *                                     peripheral's OVERFLOWS)
 *
 * read_cyc is the clock cycles spent reading the measure's two records (polling
 * included), fix_cyc those of alo_fix(); both from the peripheral's TIMESTAMP.
 * At start it checks the peripheral and writes the settings, then prints "BOOT <status>
 * <word>" (the boot check's status and the ID, or the word that did not match) and
 * "READY", or "HALT <status>" if either failed.
 *
 * Which transmitter a record belongs to follows from the beacon's schedule, built in
 * (fw_config.h): bursts every FW_BURST_PERIOD_CYC, Tx1 first, alternating; the first at
 * FW_FIRST_BURST_CYC. sw.fixed_point.burst_slots is the same rule in Python. */
#include <stdint.h>

#include "alo_fixed.h"
#include "dtoa.h"
#include "fw_config.h"
#include "soc.h"

static void put_str(const char *s)
{
    while (*s)
        uart_putc(*s++);
}

static void put_int(int64_t v)
{
    char buf[24];
    int n = 0;
    uint64_t u = v < 0 ? -(uint64_t)v : (uint64_t)v;
    do {
        buf[n++] = (char)('0' + u % 10);
        u /= 10;
    } while (u);
    if (v < 0)
        uart_putc('-');
    while (n)
        uart_putc(buf[--n]);
}

static void put_hex(uint32_t v)
{
    put_str("0x");
    for (int i = 28; i >= 0; i -= 4)
        uart_putc("0123456789abcdef"[(v >> i) & 15]);
}

/* The burst slot of each complete record: from the first burst's time for the first
 * record, then from the previous record's (so that a wrapping timestamp does no harm, as
 * long as complete records are less than 2^32 cycles apart: 86 s at 50 MHz). */
struct slots {
    int started;
    uint32_t t, k;
};

static uint32_t slot_of(struct slots *s, uint32_t t_first)
{
    if (!s->started) {
        s->k = (t_first - FW_FIRST_BURST_CYC + FW_SLOT_LEAD_CYC) / FW_BURST_PERIOD_CYC;
        s->started = 1;
    } else {
        s->k += (t_first - s->t + FW_BURST_PERIOD_CYC / 2) / FW_BURST_PERIOD_CYC;
    }
    s->t = t_first;
    return s->k;
}

#define BATCH 4

int main(void)
{
    static struct dtoa dev;
    static struct dtoa_record batch[BATCH];
    static struct slots slots;
    int32_t counts[2][2];
    uint32_t pending = 0xFFFFFFFFu;        /* the measure whose Tx1 record is in counts[0] */
    uint32_t read_cyc = 0, lost = 0;

    /* The settings first, the lines after: a burst may come while the UART is busy. */
    enum dtoa_status status = dtoa_boot(&dev), boot = status;
    if (status == DTOA_OK)
        status = dtoa_configure(fw_settings, FW_SETTINGS_COUNT);
    put_str("BOOT ");
    put_int(boot);
    uart_putc(' ');
    put_hex(dev.found);
    uart_putc('\n');
    if (status != DTOA_OK) {
        put_str("HALT ");
        put_int(status);
        uart_putc('\n');
        soc_leds(2);
        for (;;)
            ;
    }
    put_str("READY\n");
    soc_leds(1);
    for (;;) {
        uint32_t start = dtoa_read(DTOA_TIMESTAMP_ADDR);
        int n = dtoa_poll(&dev, batch, BATCH);
        uint32_t polled = dtoa_read(DTOA_TIMESTAMP_ADDR);
        if (dev.lost_seen != lost) {
            lost = dev.lost_seen;
            put_str("LOST ");
            put_int(lost);
            uart_putc(' ');
            put_int(dev.torn);
            uart_putc(' ');
            put_int(dtoa_read(DTOA_OVERFLOWS_ADDR));
            uart_putc('\n');
        }
        if (n == 0)
            continue;
        uint32_t spent = (polled - start) / (uint32_t)n;
        for (int i = 0; i < n; i++) {
            const struct dtoa_record *rec = &batch[i];
            put_str("REC ");
            put_int(rec->seq);
            uart_putc('\n');
            if (!dtoa_record_complete(rec))
                continue;
            uint32_t k = slot_of(&slots, rec->t_first), measure = k / 2;
            if (k % 2 == 0) {                       /* Tx1 */
                counts[0][0] = rec->delay[1];
                counts[0][1] = rec->delay[2];
                pending = measure;
                read_cyc = spent;
                continue;
            }
            if (pending != measure)                 /* Tx2 without its Tx1 */
                continue;
            counts[1][0] = rec->delay[1];
            counts[1][1] = rec->delay[2];
            pending = 0xFFFFFFFFu;
            struct alo_fix fix;
            uint32_t t0 = dtoa_read(DTOA_TIMESTAMP_ADDR);
            int ok = alo_fix(counts, &fw_alo, &fix);
            uint32_t fix_cyc = dtoa_read(DTOA_TIMESTAMP_ADDR) - t0;
            if (!ok) {
                put_str("NOFIX ");
                put_int(measure);
                uart_putc('\n');
                continue;
            }
            put_str("FIX ");
            put_int(measure);
            uart_putc(' ');
            put_int(fix.x_um);
            uart_putc(' ');
            put_int(fix.y_um);
            uart_putc(' ');
            put_int(fix.heading_cdeg);
            uart_putc(' ');
            put_int(read_cyc + spent);
            uart_putc(' ');
            put_int(fix_cyc);
            uart_putc('\n');
        }
    }
}
