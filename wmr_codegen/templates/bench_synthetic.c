/* `wmr-codegen bench`: the C step on synthetic inputs, 15 batches of 20 000 steps. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "wmr_controller.h"
static double now_ns(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec; }
int main(void) {
    wmr_controller_state s; wmr_meas m = {0}; wmr_ref r = {0}; wmr_real tau[2]; double best[15]; int rep, k;
    volatile wmr_real sink = 0;
    wmr_controller_init(&s);
    r.x_D = (wmr_real)4.0; r.y_D = (wmr_real)-0.5; r.xdot_D = (wmr_real)0.4; r.ydot_D = (wmr_real)0.3;
    for (rep = 0; rep < 15; ++rep) {
        double t0 = now_ns();
        for (k = 0; k < 20000; ++k) {
            m.phidot_R = (wmr_real)(k % 7); m.x_M = (wmr_real)(0.0001 * (double)k);
            wmr_controller_step(&s, &m, &r, (wmr_real)0.001, tau);
            sink += tau[0];
        }
        best[rep] = (now_ns() - t0) / 20000.0;
        wmr_controller_init(&s);
    }
    for (rep = 0; rep < 15; ++rep) printf("%.3f\n", best[rep]);
    return sink != sink;
}
