${banner}/*
 * The firmware of this robot in a closed loop on the host: the estimator (wmr_estimator.h) turns
 * what the sensors deliver into the controller's measurement, the controller (wmr_controller.h)
 * computes the torques, the drive clips them at its limit, and the generated plant
 * (wmr_plant.h, the robot's model (1)-(5) with the scenario's slips) moves. The sensors are those
 * a robot has: quantised wheel encoders, a gyro with a bias, a random walk of the bias and white
 * noise, and pose fixes that arrive late and noisy; a seeded generator draws their noise, so a
 * run is repeatable. At the end it prints the figures of the steady state and PASS or FAIL
 * against the bounds below.
 *
 *   make run                       # both precisions: ./example and ./example_float
 *   ./example [SECONDS [SEED]]     # a shorter run (steady state from the middle), another draw
 *
 * Exit status: 0 PASS, 1 FAIL (a bound missed, or a step refused), 2 bad arguments.
 * Every number of the robot is in the generated headers: its parameters (wmr_plant_default_params),
 * its ratings (WMR_TORQUE_LIMIT, WMR_TOP_SPEED), the estimator's latency and settings; this file
 * holds the scenario, the sensors' figures and the bounds. Nothing is allocated; the states of
 * the estimator and the controller are the caller's (here on main's stack).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "wmr_controller.h"
#include "wmr_estimator.h"
#include "wmr_plant.h"

#ifdef WMR_USE_FLOAT
#define EX_SIN sinf
#define EX_COS cosf
#define EX_FLOOR floorf
#define EX_PRECISION "float32"
#else
#define EX_SIN sin
#define EX_COS cos
#define EX_FLOOR floor
#define EX_PRECISION "double"
#endif
#define EX_R(x) ((wmr_real)(x))
#define EX_PI 3.14159265358979323846

/* The scenario: ${scenario_source} (its reference, slips and start). A signal is
 * offset + rate t + c cos(omega t) + s sin(omega t). */
typedef struct {
    double offset, rate, c, s, omega;
} ex_signal;

static const ex_signal EX_TARGET[2] = { /* x_D, y_D (m) */
${target}
};
static const ex_signal EX_SLIP[3] = { /* gamma_R', gamma_L', eta' (m/s) */
${slip}
};
static const double EX_POSE0[3] = {${pose0}}; /* x_M (m), y_M (m), theta (rad) */
static const double EX_SPEEDS0[2] = {${speeds0}}; /* phi_R', phi_L' (rad/s) */
static const double EX_TAU_DIST[2] = {${tau_dist}}; /* N m, a constant disturbance torque */
#define EX_DURATION ${duration} /* s */
#define EX_STEADY_FROM ${steady_from} /* s: the steady state's window starts here */
#define EX_TAU_MAX (${tau_max}) /* N m: the drive's limit, the plant clips each wheel's torque at it */
#define EX_RATE ${rate} /* Hz: the rate the estimator was generated for */
#define EX_DT (1.0 / EX_RATE)

/* The sensors (${suite_source}). */
#define EX_COUNTS_PER_REV ${counts_per_rev}
#define EX_GYRO_DENSITY ${gyro_density} /* rad/s/sqrt(Hz), white noise */
#define EX_GYRO_BIAS ${gyro_bias} /* rad/s, at the start */
#define EX_GYRO_BIAS_WALK ${gyro_bias_walk} /* rad/s/sqrt(s) */
#define EX_FIX_PERIOD ${fix_period} /* samples between two fixes */
#define EX_FIX_POSITION_SIGMA ${fix_position_sigma} /* m, on x and y */
#define EX_FIX_HEADING_SIGMA ${fix_heading_sigma} /* rad */
#define EX_FIX_DROPOUT ${fix_dropout} /* probability that a fix is lost */
#define EX_SEED ${seed}
#if WMR_EST_LATENCY != ${latency}
#error "the estimator was generated for another fix latency than these sensors' (regenerate both)"
#endif

/* The bounds (the ${suite} row): steady state t >= EX_STEADY_FROM. */
static const double EX_MAX_E[2] = {${max_e}}; /* m, max |e| of the true pose, per component of (13) */
#define EX_MAX_PEAK ${max_peak} /* N m, max |tau| applied */
#define EX_MAX_VARIATION ${max_variation} /* N m a sample, mean |tau_k - tau_k-1| */
#define EX_MAX_ESTIMATOR_RMS ${max_estimator_rms} /* m, RMS of the estimate's position error */
#define EX_P_C ${index_c} /* where c (M to the tracked point P) is in the plant's parameters */
#define EX_DIAG_VD ${diag_vd} /* where v_d (R, then L) is in the controller's diagnostics */
static const char* const EX_PARAM_NAMES[WMR_PLANT_N_PARAMS] = {${param_names}};

/* splitmix64: a small, seeded, portable generator; Box-Muller for the normal draws. */
typedef struct {
    uint64_t s;
    double spare;
    int has_spare;
} ex_rng;

static uint64_t ex_next(ex_rng* g) {
    uint64_t z = (g->s += UINT64_C(0x9E3779B97F4A7C15));
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

static double ex_uniform(ex_rng* g) { /* in (0, 1] */
    return ((double)(ex_next(g) >> 11) + 1.0) * (1.0 / 9007199254740992.0);
}

static double ex_normal(ex_rng* g) {
    double r, a;
    if (g->has_spare) {
        g->has_spare = 0;
        return g->spare;
    }
    r = sqrt(-2.0 * log(ex_uniform(g)));
    a = 2.0 * EX_PI * ex_uniform(g);
    g->spare = r * sin(a);
    g->has_spare = 1;
    return r * cos(a);
}

/* The signal (order 0) or its time derivative (order 1) at t. */
static wmr_real ex_signal_at(const ex_signal* s, wmr_real t, int order) {
    const wmr_real w = EX_R(s->omega), ct = EX_COS(w * t), st = EX_SIN(w * t);
    if (order == 0) {
        return EX_R(s->offset) + EX_R(s->rate) * t + EX_R(s->c) * ct + EX_R(s->s) * st;
    }
    return EX_R(s->rate) - EX_R(s->c) * w * st + EX_R(s->s) * w * ct;
}

static void ex_slip(wmr_real t, wmr_real slip[3], wmr_real slip_rate[3]) {
    int i;
    for (i = 0; i < 3; ++i) {
        slip[i] = ex_signal_at(&EX_SLIP[i], t, 0);
        slip_rate[i] = ex_signal_at(&EX_SLIP[i], t, 1);
    }
}

/* The world: the plant's true state and the sensors' own (true wheel angles, the gyro's bias,
 * the poses of the last WMR_EST_LATENCY samples that the fixes report late). */
typedef struct {
    wmr_real params[WMR_PLANT_N_PARAMS];
    wmr_real x[WMR_PLANT_N_X];
    wmr_real phi[2];
    double bias;
#if WMR_EST_LATENCY > 0
    wmr_real line[WMR_EST_LATENCY][3];
#endif
    ex_rng rng;
} ex_world;

/* The figures of the steady state, as summary.json names them (accumulated in double). */
typedef struct {
    long n_ss, n_limit, n_speed_bound;
    double max_e[2], peak[2], variation_sum[2], est2_sum, peak_speed;
    wmr_real prev[2];
} ex_figures;

static void ex_world_init(ex_world* w, uint64_t seed) {
    int i;
    wmr_plant_default_params(w->params);
    for (i = 0; i < 3; ++i) {
        w->x[i] = EX_R(EX_POSE0[i]);
    }
    w->x[3] = EX_R(EX_SPEEDS0[0]);
    w->x[4] = EX_R(EX_SPEEDS0[1]);
    w->phi[0] = w->phi[1] = EX_R(0.0);
    w->bias = EX_GYRO_BIAS;
#if WMR_EST_LATENCY > 0
    for (i = 0; i < WMR_EST_LATENCY; ++i) {
        w->line[i][0] = w->x[0];
        w->line[i][1] = w->x[1];
        w->line[i][2] = w->x[2];
    }
#endif
    w->rng.s = seed;
    w->rng.has_spare = 0;
    w->rng.spare = 0.0;
}

/* What the hardware delivers at sample k: the encoders' counts as angles, the gyro on the true
 * yaw rate (its slip included), and every EX_FIX_PERIOD samples the pose of WMR_EST_LATENCY
 * samples ago with noise, unless it is lost. */
static void ex_sense(ex_world* w, long k, wmr_real t, wmr_est_frame* f) {
    static const wmr_real zero[2] = {0, 0};
    const double step = 2.0 * EX_PI / EX_COUNTS_PER_REV;
    const double n_gyro = ex_normal(&w->rng), n_walk = ex_normal(&w->rng);
    const double n_x = ex_normal(&w->rng), n_y = ex_normal(&w->rng), n_h = ex_normal(&w->rng);
    const double u_drop = ex_uniform(&w->rng);
    wmr_real slip[3], slip_rate[3], xdot[WMR_PLANT_N_X], fix[3];
    int i;
    ex_slip(t, slip, slip_rate);
    wmr_plant_xdot(w->params, w->x, zero, slip, slip_rate, zero, xdot);
    f->enc_R = EX_R(step) * EX_FLOOR(w->phi[0] / EX_R(step));
    f->enc_L = EX_R(step) * EX_FLOOR(w->phi[1] / EX_R(step));
    f->gyro = xdot[2] + EX_R(w->bias + EX_GYRO_DENSITY / sqrt(EX_DT) * n_gyro);
    w->bias += EX_GYRO_BIAS_WALK * sqrt(EX_DT) * n_walk;
#if WMR_EST_LATENCY > 0
    for (i = 0; i < 3; ++i) {
        fix[i] = w->line[k % WMR_EST_LATENCY][i];
        w->line[k % WMR_EST_LATENCY][i] = w->x[i];
    }
#else
    for (i = 0; i < 3; ++i) {
        fix[i] = w->x[i];
    }
#endif
    f->fix_x = fix[0] + EX_R(EX_FIX_POSITION_SIGMA * n_x);
    f->fix_y = fix[1] + EX_R(EX_FIX_POSITION_SIGMA * n_y);
    f->fix_theta = fix[2] + EX_R(EX_FIX_HEADING_SIGMA * n_h);
    f->fix_valid = (k % EX_FIX_PERIOD == 0) && !(u_drop <= EX_FIX_DROPOUT);
}

/* The plant over one sample with the applied torque held. The slip is taken at the sample's
 * midpoint: the plant holds it over the step, and the midpoint is its mean to O(dt^2). */
static int ex_move(ex_world* w, wmr_real t, const wmr_real applied[2]) {
    wmr_real slip[3], slip_rate[3], tau_dist[2], x_next[WMR_PLANT_N_X];
    int i;
    ex_slip(t + EX_R(EX_DT / 2), slip, slip_rate);
    tau_dist[0] = EX_R(EX_TAU_DIST[0]);
    tau_dist[1] = EX_R(EX_TAU_DIST[1]);
    if (wmr_plant_step(w->params, w->x, applied, slip, slip_rate, tau_dist, EX_R(EX_DT), x_next) != 0) {
        return 1;
    }
    for (i = 0; i < 2; ++i) { /* the true wheel angles: the trapezoid of phi' over the sample */
        w->phi[i] += EX_R(EX_DT / 2) * (w->x[3 + i] + x_next[3 + i]);
    }
    for (i = 0; i < WMR_PLANT_N_X; ++i) {
        w->x[i] = x_next[i];
    }
    return 0;
}

static void ex_accumulate(ex_figures* fig, const ex_world* w, const wmr_ref* ref, const wmr_meas* m,
                          const wmr_real tau[2], const wmr_real applied[2], const wmr_real diag[WMR_DIAG_SIZE]) {
    const double th = (double)w->x[2], dx = (double)ref->x_D - (double)w->x[0], dy = (double)ref->y_D - (double)w->x[1];
    const double e[2] = {cos(th) * dx + sin(th) * dy - (double)w->params[EX_P_C], -sin(th) * dx + cos(th) * dy};
    const double ex = (double)m->x_M - (double)w->x[0], ey = (double)m->y_M - (double)w->x[1];
    int i;
    for (i = 0; i < 2; ++i) {
        const double a = fabs((double)applied[i]);
        if (fabs(e[i]) > fig->max_e[i]) fig->max_e[i] = fabs(e[i]);
        if (a > fig->peak[i]) fig->peak[i] = a;
        if (fig->n_ss > 0) fig->variation_sum[i] += fabs((double)applied[i] - (double)fig->prev[i]);
        if (fabs((double)w->x[3 + i]) > fig->peak_speed) fig->peak_speed = fabs((double)w->x[3 + i]);
        fig->prev[i] = applied[i];
    }
    if (EX_TAU_MAX > 0 && (fabs((double)tau[0]) >= EX_TAU_MAX || fabs((double)tau[1]) >= EX_TAU_MAX)) {
        fig->n_limit += 1;
    }
    /* The wheel-speed bound: v_d is scaled so that its larger wheel is at WMR_V_MAX (to rounding). */
    if (WMR_V_MAX > 0 && (fabs((double)diag[EX_DIAG_VD]) >= WMR_V_MAX * (1 - 1e-5) ||
                          fabs((double)diag[EX_DIAG_VD + 1]) >= WMR_V_MAX * (1 - 1e-5))) {
        fig->n_speed_bound += 1;
    }
    fig->est2_sum += ex * ex + ey * ey;
    fig->n_ss += 1;
}

static int ex_check(const char* name, double value, double bound, const char* unit) {
    const int ok = value <= bound;
    printf("  %-34s %-22.6g <= %-8g %-9s %s\n", name, value, bound, unit, ok ? "ok" : "MISSED");
    return ok;
}

int main(int argc, char** argv) {
    wmr_controller_state ctl;
    wmr_estimator_state est;
    wmr_est_params ep;
    ex_world w;
    ex_figures fig = {0, 0, 0, {0, 0}, {0, 0}, {0, 0}, 0, 0, {0, 0}};
    wmr_real pose0[3];
    double duration = EX_DURATION, steady_from = EX_STEADY_FROM;
    unsigned long seed = EX_SEED;
    long k, n;
    int i, ok = 1, status = WMR_OK;
    const char* failed = "";
    char* end;

    if (argc > 3 || (argc > 1 && (duration = strtod(argv[1], &end), *end != '\0' || !(duration > 0) || duration > 1e5)) ||
        (argc > 2 && (seed = strtoul(argv[2], &end, 10), *end != '\0'))) {
        fprintf(stderr, "usage: %s [SECONDS [SEED]]  (SECONDS in (0, 1e5], SEED a whole number)\n", argv[0]);
        return 2;
    }
    if (argc > 1 && steady_from > duration / 2) {
        steady_from = duration / 2; /* as simulate --duration does */
    }
    n = (long)floor(duration * EX_RATE + 0.5);
    ex_world_init(&w, (uint64_t)seed);
    for (i = 0; i < 3; ++i) {
        pose0[i] = EX_R(EX_POSE0[i]);
    }
    /* The estimator knows the sensors' figures and starts at the known initial pose, at rest. */
    ep.encoder_sigma = EX_R(2.0 * EX_PI / EX_COUNTS_PER_REV / sqrt(12.0));
    ep.gyro_density = EX_R(EX_GYRO_DENSITY);
    ep.fix_position_sigma = EX_R(EX_FIX_POSITION_SIGMA);
    ep.fix_heading_sigma = EX_R(EX_FIX_HEADING_SIGMA);
    wmr_estimator_default_settings(&ep);
    wmr_controller_init(&ctl);
    if (wmr_estimator_init(&est, pose0, &ep) != WMR_OK) {
        fprintf(stderr, "wmr_estimator_init refused the sensors' figures\n");
        return 1;
    }

    for (k = 0; k < n && status == WMR_OK; ++k) {
        const wmr_real t = (wmr_real)k * EX_R(EX_DT);
        wmr_est_frame f;
        wmr_meas m;
        wmr_ref ref;
        wmr_real tau[2], applied[2], diag[WMR_DIAG_SIZE];
        ref.x_D = ex_signal_at(&EX_TARGET[0], t, 0);
        ref.y_D = ex_signal_at(&EX_TARGET[1], t, 0);
        ref.xdot_D = ex_signal_at(&EX_TARGET[0], t, 1);
        ref.ydot_D = ex_signal_at(&EX_TARGET[1], t, 1);
        ex_sense(&w, k, t, &f);
        if ((status = wmr_estimator_step(&est, &f, EX_R(EX_DT), &m)) != WMR_OK) {
            failed = "wmr_estimator_step";
            break;
        }
        if ((status = wmr_controller_step_diag(&ctl, &m, &ref, EX_R(EX_DT), tau, diag)) != WMR_OK) {
            failed = "wmr_controller_step_diag";
            break;
        }
        for (i = 0; i < 2; ++i) {
            applied[i] = tau[i];
            if (EX_TAU_MAX > 0 && fabs((double)tau[i]) > EX_TAU_MAX) {
                applied[i] = tau[i] > 0 ? EX_R(EX_TAU_MAX) : EX_R(-(EX_TAU_MAX));
            }
        }
        if ((double)k * EX_DT >= steady_from) {
            ex_accumulate(&fig, &w, &ref, &m, tau, applied, diag);
        }
        if (ex_move(&w, t, applied) != 0 || !(fabs((double)w.x[0]) + fabs((double)w.x[1]) + fabs((double)w.x[2]) +
                                              fabs((double)w.x[3]) + fabs((double)w.x[4]) < 1e30)) {
            status = -1;
            failed = "the plant (a non-finite state)";
            break;
        }
    }

    printf("%s on %s, %s sensors, %s: %g s at %g Hz, seed %lu\n", argv[0], "${scenario}", "${suite}", EX_PRECISION, duration,
           EX_RATE, seed);
    printf("robot (wmr_plant_default_params):");
    for (i = 0; i < WMR_PLANT_N_PARAMS; ++i) {
        printf(" %s %g", EX_PARAM_NAMES[i], (double)w.params[i]);
    }
    printf("; rated top speed %g rad/s, torque limit %g N m\n", (double)WMR_TOP_SPEED, (double)WMR_TORQUE_LIMIT);
    printf("  controller %s\n  estimator  %s\n", wmr_controller_inputs_hash(), wmr_estimator_inputs_hash());
    if (status != WMR_OK) {
        printf("FAIL: %s stopped the run at t = %.3f s (status %d)\n", failed, (double)k * EX_DT, status);
        return 1;
    }
    if (fig.n_ss < 2) {
        printf("FAIL: no steady state to judge (the window starts at %g s)\n", steady_from);
        return 1;
    }
    printf("steady state, t >= %g s (%ld samples):\n", steady_from, fig.n_ss);
    ok &= ex_check("steady_state_max_abs_e[0]", fig.max_e[0], EX_MAX_E[0], "m");
    ok &= ex_check("steady_state_max_abs_e[1]", fig.max_e[1], EX_MAX_E[1], "m");
    ok &= ex_check("steady_state_peak_abs_tau[0]", fig.peak[0], EX_MAX_PEAK, "N m");
    ok &= ex_check("steady_state_peak_abs_tau[1]", fig.peak[1], EX_MAX_PEAK, "N m");
    ok &= ex_check("tau_variation[0]", fig.variation_sum[0] / (double)(fig.n_ss - 1), EX_MAX_VARIATION, "N m");
    ok &= ex_check("tau_variation[1]", fig.variation_sum[1] / (double)(fig.n_ss - 1), EX_MAX_VARIATION, "N m");
    ok &= ex_check("steady_state_saturated_fraction", (double)fig.n_limit / (double)fig.n_ss, 0.0, "");
    ok &= ex_check("estimator_rms_position_error", sqrt(fig.est2_sum / (double)fig.n_ss), EX_MAX_ESTIMATOR_RMS, "m");
    printf("  %-34s %-22.6g (rad/s; not judged)\n", "steady_state_peak_wheel_speed", fig.peak_speed);
    printf("  %-34s %-22.6g (share with a wheel's command at WMR_V_MAX = %g rad/s; not judged)\n",
           "steady_state_speed_bound_fraction", (double)fig.n_speed_bound / (double)fig.n_ss, (double)WMR_V_MAX);
    printf("%s\n", ok ? "PASS" : "FAIL");
    return ok ? 0 : 1;
}
