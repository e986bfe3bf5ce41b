/* Driver of the DTOA peripheral; see dtoa.h. */
#include "dtoa.h"

#include "soc.h"

#define FIELD(word, reg, field) (((word) & DTOA_##reg##_##field##_MASK) >> DTOA_##reg##_##field##_SHIFT)

uint32_t dtoa_read(uint32_t offset)
{
    return *(volatile uint32_t *)(DTOA_BASE + offset);
}

void dtoa_write(uint32_t offset, uint32_t value)
{
    *(volatile uint32_t *)(DTOA_BASE + offset) = value;
}

enum dtoa_status dtoa_boot(struct dtoa *dev)
{
    uint32_t word;
    dev->records_read = dev->lost_seen = dev->torn = 0;
    if ((dev->found = dtoa_read(DTOA_ID_ADDR)) != DTOA_CFG_ID_WORD)
        return DTOA_NO_PERIPHERAL;
    word = dtoa_read(DTOA_VERSION_ADDR);
    if (FIELD(word, VERSION, MAJOR) != FIELD(DTOA_VERSION_RESET, VERSION, MAJOR)) {
        dev->found = word;
        return DTOA_BAD_VERSION;
    }
    if ((word = dtoa_read(DTOA_CHANNELS_ADDR)) != DTOA_CFG_CHANNELS
        || (word = dtoa_read(DTOA_CLK_FREQ_ADDR)) != DTOA_CFG_CLK_FREQ_HZ
        || (word = dtoa_read(DTOA_RING_ADDR)) != DTOA_RING_RESET) {
        dev->found = word;
        return DTOA_BAD_GEOMETRY;
    }
    dev->last_seq = dtoa_read(DTOA_ACK_ADDR);
    return DTOA_OK;
}

enum dtoa_status dtoa_configure(const uint32_t (*settings)[2], int count)
{
    soc_bus_error();                    /* start from a clear latch */
    for (int i = 0; i < count; i++) {
        dtoa_write(settings[i][0], settings[i][1]);
        if (soc_bus_error())
            return DTOA_SETTING_REFUSED;
    }
    return DTOA_OK;
}

/* Read record `seq` into *rec: 1, or 0 if it was overwritten before it was read, -1 if
 * while it was read. */
static int read_record(uint32_t seq, struct dtoa_record *rec)
{
    rec->seq = dtoa_read(dtoa_record_address(seq, DTOA_REC_SEQ / 4));
    if (rec->seq != seq)
        return 0;
    rec->flags = dtoa_read(dtoa_record_address(seq, DTOA_REC_FLAGS / 4));
    rec->t_first = dtoa_read(dtoa_record_address(seq, DTOA_REC_T_FIRST / 4));
    for (uint32_t k = 0; k < DTOA_CFG_CHANNELS; k++)
        rec->delay[k] = (int32_t)dtoa_read(dtoa_record_address(seq, DTOA_REC_DELAY0 / 4 + k));
    /* The commit: ERR (seen in the SoC's latch, the CPU has no error input) means a word
     * of this slot was written after the reads above. */
    soc_bus_error();
    dtoa_write(DTOA_ACK_ADDR, seq);
    return soc_bus_error() ? -1 : 1;
}

int dtoa_poll(struct dtoa *dev, struct dtoa_record *out, int max)
{
    uint32_t newest = dtoa_read(DTOA_SEQ_ADDR);
    uint32_t seq = dev->last_seq + 1;
    int n = 0;
    while (newest - seq < 0x80000000u && n < max) {   /* seq <= newest, modulo 2^32 */
        if (newest - seq >= DTOA_CFG_RING_DEPTH) {
            /* Already overwritten: skip to the oldest record still in the ring. */
            uint32_t oldest = newest - DTOA_CFG_RING_DEPTH + 1;
            dev->lost_seen += oldest - seq;
            seq = oldest;
            continue;
        }
        int got = read_record(seq, &out[n]);
        if (got > 0) {
            n++;
            dev->records_read++;
        } else {
            dev->lost_seen++;
            dev->torn += got < 0;
        }
        dev->last_seq = seq;
        seq++;
    }
    return n;
}

int dtoa_record_complete(const struct dtoa_record *rec)
{
    /* OVERFLOW says that writing this record overwrote an unread one: the measure itself
     * is good. */
    uint32_t all = (1u << DTOA_CFG_CHANNELS) - 1;
    return FIELD(rec->flags, FLAG, VALID) == all
           && (rec->flags & (DTOA_FLAG_TIMEOUT_MASK | DTOA_FLAG_REJECTED_MASK | DTOA_FLAG_INCOMPLETE_MASK
                             | DTOA_FLAG_SATURATED_MASK)) == 0;
}
