/* Helpers every model may use: problem lists and round-trip number formatting. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ftc_model.h"

void ftc_problem(FtcProblems *p, const char *fmt, ...) {
    static const char ellipsis[] = "...";
    size_t room = sizeof p->text - p->len;
    p->count++;
    if (room <= sizeof ellipsis) return;  /* already truncated */
    if (p->count > 1) {
        int n = snprintf(p->text + p->len, room, "; ");
        p->len += (size_t)n < room ? (size_t)n : room - 1;
        room = sizeof p->text - p->len;
    }
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(p->text + p->len, room, fmt, ap);
    va_end(ap);
    if (n < 0) return;
    if ((size_t)n >= room) {  /* cut: end with "..." so a reader sees the list is longer */
        p->len = sizeof p->text - 1;
        memcpy(p->text + p->len - (sizeof ellipsis - 1), ellipsis, sizeof ellipsis - 1);
        p->text[p->len] = '\0';
    } else {
        p->len += (size_t)n;
    }
}

/* Python's repr of a float: the fewest significant digits that read back as x,
 * positional for 1e-4 <= |x| < 1e16 ("0.001", "1500.0"), else "1e-05", "1.5e+16". */
const char *ftc_repr(char *buf, double x) {
    if (isnan(x)) return strcpy(buf, "nan");
    if (isinf(x)) return strcpy(buf, x > 0 ? "inf" : "-inf");
    int prec = 1;
    for (; prec < 17; prec++) {
        snprintf(buf, 32, "%.*e", prec - 1, x);
        if (strtod(buf, NULL) == x) break;
    }
    snprintf(buf, 32, "%.*e", prec - 1, x);
    int e = atoi(strchr(buf, 'e') + 1);
    if (x != 0.0 && (e < -4 || e >= 16)) return buf;
    int decimals = prec - 1 - e;
    snprintf(buf, 32, "%.*f", decimals > 0 ? decimals : 0, x);
    if (!strchr(buf, '.')) strcat(buf, ".0");
    return buf;
}
