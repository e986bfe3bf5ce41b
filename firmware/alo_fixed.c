/* The ALO closed form in integers; see alo_fixed.h and sw/fixed_point.py, whose steps
 * these follow one for one. */
#include "alo_fixed.h"

/* Python's >> on a signed value: floor(x / 2^n). (C leaves >> of a negative value to
 * the implementation.) */
static int64_t asr(int64_t x, int n)
{
    return x >= 0 ? x >> n : ~(~x >> n);
}

/* Python's //: floor(a / b), b != 0. */
static int64_t floordiv(int64_t a, int64_t b)
{
    int64_t q = a / b;
    return (a % b != 0 && (a < 0) != (b < 0)) ? q - 1 : q;
}

static int bit_length(uint64_t n)
{
    return n ? 64 - __builtin_clzll(n) : 0;
}

uint64_t alo_isqrt(uint64_t n)
{
    /* floor(sqrt(n)) digit by digit, two bits of n a step: shifts, adds and compares only
     * (RV32I has no divider; Python's Newton iteration divides, 64 bits at a time, and gives
     * the same floor, which is unique). */
    uint64_t x = 0, rest = n, bit = (uint64_t)1 << 62;
    while (bit > rest)
        bit >>= 2;
    while (bit) {
        if (rest >= x + bit) {
            rest -= x + bit;
            x = (x >> 1) + bit;
        } else {
            x >>= 1;
        }
        bit >>= 2;
    }
    /* x = floor(sqrt(n)) and rest = n - x^2; round to nearest: (x + 1/2)^2 > n  <=>  x < rest + 1 */
    return x < rest ? x + 1 : x;
}

/* atan(2^-i) in centidegrees x 2^8: sw.fixed_point._ATAN_TABLE (the tests compare). */
static const int32_t atan_table[24] = {
    1152000, 680065, 359328, 182400, 91554, 45822, 22916, 11459,
    5730, 2865, 1432, 716, 358, 179, 90, 45,
    22, 11, 6, 3, 1, 1, 0, 0,
};

static int64_t iabs(int64_t v)
{
    return v < 0 ? -v : v;
}

int64_t alo_atan2_cdeg(int64_t y, int64_t x)
{
    if (x == 0 && y == 0)
        return 0;
    int64_t angle = 0;
    if (x < 0) {                    /* rotate by 180 degrees into the right half-plane */
        x = -x;
        y = -y;
        angle = y <= 0 ? 18000 * 256 : -18000 * 256;
    }
    /* Scale to 30 bits so that the shifts keep precision for small and large inputs. */
    int64_t big = iabs(x) > iabs(y) ? iabs(x) : iabs(y);
    int shift = 30 - bit_length((uint64_t)big);
    if (shift >= 0) {
        x *= (int64_t)1 << shift;
        y *= (int64_t)1 << shift;
    } else {
        x = asr(x, -shift);
        y = asr(y, -shift);
    }
    for (int i = 0; i < 24; i++) {
        int64_t nx, ny;
        if (y > 0) {
            nx = x + asr(y, i);
            ny = y - asr(x, i);
            angle += atan_table[i];
        } else {
            nx = x - asr(y, i);
            ny = y + asr(x, i);
            angle -= atan_table[i];
        }
        x = nx;
        y = ny;
    }
    int64_t result = asr(angle + 128, 8);
    return result > 18000 ? result - 36000 : result;
}

/* (wx, wy) scaled to length 2^14. */
static void unit_q14(int64_t wx, int64_t wy, int64_t unit[2])
{
    int64_t big = iabs(wx) > iabs(wy) ? iabs(wx) : iabs(wy);
    if (big == 0) {
        unit[0] = unit[1] = 0;
        return;
    }
    int shift = bit_length((uint64_t)big) - 30;
    if (shift < 0)
        shift = 0;
    wx = wx >= 0 ? wx >> shift : -((-wx) >> shift);
    wy = wy >= 0 ? wy >> shift : -((-wy) >> shift);
    int64_t norm = (int64_t)alo_isqrt((uint64_t)(wx * wx + wy * wy));
    unit[0] = floordiv(wx * 16384, norm);
    unit[1] = floordiv(wy * 16384, norm);
}

int alo_fix(const int32_t counts[2][2], const struct alo_config *cfg, struct alo_fix *out)
{
    const int64_t a = cfg->a, b = cfg->b, k = cfg->path_q16;
    int64_t d[2][2], rho[2];
    for (int t = 0; t < 2; t++)
        for (int j = 0; j < 2; j++)
            d[t][j] = asr(-(int64_t)counts[t][j] * k + (1 << 15), 16);
    for (int t = 0; t < 2; t++) {
        int64_t s2 = d[t][0] * d[t][0] + d[t][1] * d[t][1];
        if (s2 >= a * a)
            return 0;
        int64_t num = cfg->h[t] * (int64_t)alo_isqrt((uint64_t)s2);
        int64_t den = (int64_t)alo_isqrt((uint64_t)(a * a - s2));
        rho[t] = floordiv(num + den / 2, den);
    }
    int64_t r1s = rho[0] * rho[0], r2s = rho[1] * rho[1];
    int64_t x = floordiv(r1s - r2s + b * b + b, 2 * b);
    int64_t rest = r1s - x * x;
    int64_t y = (int64_t)alo_isqrt((uint64_t)(rest > 0 ? rest : 0));
    int64_t best_agree = 0, best_y = 0, best[2][2] = {{0}};
    for (int pass = 0; pass < 2; pass++) {
        int64_t sign = pass == 0 ? 1 : -1, units[2][2];
        for (int t = 0; t < 2; t++) {
            int64_t px = (t == 0 ? 0 : b) - x, py = -sign * y;   /* robot to projection */
            int64_t d1 = d[t][0], d2 = d[t][1];
            /* w = P conj(D): points along the heading (P rotated back by alpha). */
            unit_q14(px * d1 + py * d2, py * d1 - px * d2, units[t]);
        }
        int64_t agree = units[0][0] * units[1][0] + units[0][1] * units[1][1];
        if (pass == 0 || agree > best_agree) {
            best_agree = agree;
            best_y = sign * y;
            for (int t = 0; t < 2; t++)
                best[t][0] = units[t][0], best[t][1] = units[t][1];
        }
    }
    out->x_um = asr(x + 4, 3);
    out->y_um = best_y >= 0 ? asr(best_y + 4, 3) : -asr(-best_y + 4, 3);
    out->heading_cdeg = alo_atan2_cdeg(best[0][1] + best[1][1], best[0][0] + best[1][0]);
    return 1;
}
