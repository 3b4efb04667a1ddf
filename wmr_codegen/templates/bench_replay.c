/* `wmr-codegen bench`: the C step replayed on a recorded closed-loop trajectory.
 * Usage: bench_replay FILE REPEATS. FILE holds N records of 10 doubles (meas[5], ref[4], dt),
 * native byte order. The controller is re-initialised before each pass, so every pass
 * sees the memory trajectory of the recorded run. Prints, for each step, the fastest of
 * REPEATS passes in ns (the minimum removes the scheduler's and the cache's noise), after a
 * first line with the clock's own overhead (the fastest empty timing window), not subtracted. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>

#include "wmr_controller.h"

#define MAX_STEPS 200000

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}

static double rec[MAX_STEPS][10];
static double best[MAX_STEPS];

int main(int argc, char** argv) {
    wmr_controller_state s;
    FILE* f;
    long n, k;
    int rep, repeats;
    volatile wmr_real sink = 0;
    if (argc != 3 || sscanf(argv[2], "%d", &repeats) != 1 || repeats < 1) {
        fprintf(stderr, "usage: bench_replay FILE REPEATS\n");
        return 2;
    }
    f = fopen(argv[1], "rb");
    if (!f) {
        return 2;
    }
    n = (long)fread(rec, sizeof rec[0], MAX_STEPS, f);
    fclose(f);
    {
        double overhead = 1e30;
        for (k = 0; k < 10000; ++k) {
            double t0 = now_ns();
            double t = now_ns() - t0;
            overhead = t < overhead ? t : overhead;
        }
        printf("%.1f\n", overhead);
    }
    for (rep = 0; rep < repeats; ++rep) {
        wmr_controller_init(&s);
        for (k = 0; k < n; ++k) {
            wmr_meas m;
            wmr_ref r;
            wmr_real tau[2];
            double t0, t;
            m.x_M = (wmr_real)rec[k][0]; m.y_M = (wmr_real)rec[k][1]; m.theta = (wmr_real)rec[k][2];
            m.phidot_R = (wmr_real)rec[k][3]; m.phidot_L = (wmr_real)rec[k][4];
            r.x_D = (wmr_real)rec[k][5]; r.y_D = (wmr_real)rec[k][6];
            r.xdot_D = (wmr_real)rec[k][7]; r.ydot_D = (wmr_real)rec[k][8];
            t0 = now_ns();
            if (wmr_controller_step(&s, &m, &r, (wmr_real)rec[k][9], tau) != 0) {
                return 1;
            }
            t = now_ns() - t0;
            sink += tau[0];
            if (rep == 0 || t < best[k]) {
                best[k] = t;
            }
        }
    }
    for (k = 0; k < n; ++k) {
        printf("%.1f\n", best[k]);
    }
    return sink != sink;
}
