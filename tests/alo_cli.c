/* Host driver of firmware/alo_fixed.c for tests/test_firmware.py: one query per line.
 *   fix a b h1 h2 path_q16 c00 c01 c10 c11  ->  ok x_um y_um heading_cdeg
 *   isqrt n                                 ->  root
 *   atan y x                                ->  centidegrees */
#include <stdio.h>
#include <string.h>

#include "alo_fixed.h"

int main(void)
{
    char op[8];
    while (scanf("%7s", op) == 1) {
        if (!strcmp(op, "fix")) {
            struct alo_config cfg;
            long long c[4];
            int32_t counts[2][2];
            struct alo_fix fix = {0, 0, 0};
            if (scanf("%lld %lld %lld %lld %lld %lld %lld %lld %lld", (long long *)&cfg.a, (long long *)&cfg.b,
                      (long long *)&cfg.h[0], (long long *)&cfg.h[1], (long long *)&cfg.path_q16,
                      &c[0], &c[1], &c[2], &c[3]) != 9)
                return 2;
            for (int i = 0; i < 4; i++)
                counts[i / 2][i % 2] = (int32_t)c[i];
            int ok = alo_fix(counts, &cfg, &fix);
            printf("%d %lld %lld %lld\n", ok, (long long)fix.x_um, (long long)fix.y_um, (long long)fix.heading_cdeg);
        } else if (!strcmp(op, "isqrt")) {
            unsigned long long n;
            if (scanf("%llu", &n) != 1)
                return 2;
            printf("%llu\n", (unsigned long long)alo_isqrt(n));
        } else if (!strcmp(op, "atan")) {
            long long y, x;
            if (scanf("%lld %lld", &y, &x) != 2)
                return 2;
            printf("%lld\n", (long long)alo_atan2_cdeg(y, x));
        } else {
            return 2;
        }
    }
    return 0;
}
