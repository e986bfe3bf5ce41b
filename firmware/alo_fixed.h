/* The ALO closed form in integers: the C twin of sw/fixed_point.py, bit for bit.
 *
 * Lengths in L = 1/8 um (one 20 ns cycle of sound path is 55 L), so that every
 * intermediate value stays below 2^63 for rooms up to 50 m across; int64_t throughout.
 * Every shift and division rounds as Python's >> and // do (towards minus infinity),
 * so that the results equal sw.fixed_point.alo_integer's exactly
 * (tests/test_firmware.py compares them on random and corner-case inputs). */
#ifndef ALO_FIXED_H
#define ALO_FIXED_H

#include <stdint.h>

/* The installation, from sw.fixed_point.FixedConfig (generated into config.h). */
struct alo_config {
    int64_t a;          /* receiver spacing, L */
    int64_t b;          /* Tx2's x, L (Tx1 at the origin) */
    int64_t h[2];       /* the transmitters' heights above the receivers' plane, L */
    int64_t path_q16;   /* sound path per clock cycle, L, Q16 */
};

struct alo_fix {
    int64_t x_um, y_um;     /* position, micrometres */
    int64_t heading_cdeg;   /* heading, centidegrees in (-18000, 18000] */
};

/* Integer square root rounded to nearest. */
uint64_t alo_isqrt(uint64_t n);

/* atan2(y, x) in centidegrees, (-18000, 18000], by CORDIC: shifts and adds only. */
int64_t alo_atan2_cdeg(int64_t y, int64_t x);

/* One fix from the arrival differences in clock cycles, later minus reference, per
 * transmitter: counts[t] = {dt2, dt3}. Returns 1, or 0 (and *out untouched) where a
 * difference is larger than the spacing allows. */
int alo_fix(const int32_t counts[2][2], const struct alo_config *cfg, struct alo_fix *out);

#endif /* ALO_FIXED_H */
