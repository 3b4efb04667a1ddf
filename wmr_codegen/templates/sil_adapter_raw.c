/* wmr-codegen: the exported estimator and controller behind the loop's controller port, cut at
 * the raw sensor frame (LoopDefinition.controller_port(cut="raw")). Compiled with
 * wmr_estimator.c and wmr_controller.c into the SIL library (wmr_codegen.estimator.cbuild);
 * the stages driver (sil_driver.c) calls wmr_sil_raw once a sample: the estimator's step on
 * the frame, then the controller's step on its measurement, as the PIL target does. */
#include "wmr_estimator.h"

typedef struct {
    wmr_estimator_state est;
    wmr_controller_state ctl;
} wmr_sil_pair;

int wmr_sil_pair_size(void);
int wmr_sil_pair_init(void* user, const double* pose0, const double* params);
int wmr_sil_raw(void* user, const double* frame, const double* ref, double dt, double* tau, double* diag,
                double* mem_before, double* seen);

int wmr_sil_pair_size(void)
{
    return (int)sizeof(wmr_sil_pair);
}

/* params: the estimator's wmr_est_params in order. */
int wmr_sil_pair_init(void* user, const double* pose0, const double* params)
{
    wmr_sil_pair* pair = (wmr_sil_pair*)user;
    wmr_real pose[3];
    wmr_est_params p;
    int i;
    for (i = 0; i < 3; ++i) pose[i] = (wmr_real)pose0[i];
    p.encoder_sigma = (wmr_real)params[0];
    p.gyro_density = (wmr_real)params[1];
    p.fix_position_sigma = (wmr_real)params[2];
    p.fix_heading_sigma = (wmr_real)params[3];
    p.q_bias = (wmr_real)params[4];
    p.q_slip = (wmr_real)params[5];
    p.q_lateral = (wmr_real)params[6];
    p.q_slip_rate = (wmr_real)params[7];
    p.output_gain = (wmr_real)params[8];
    p.wheel_bandwidth = (wmr_real)params[9];
    p.innovation_gate = (wmr_real)params[10];
    p.reset_after = (wmr_real)params[11];
    wmr_controller_init(&pair->ctl);
    return wmr_estimator_init(&pair->est, pose, &p);
}

int wmr_sil_raw(void* user, const double* frame, const double* ref, double dt, double* tau, double* diag,
                double* mem_before, double* seen)
{
    wmr_sil_pair* pair = (wmr_sil_pair*)user;
    wmr_est_frame f;
    wmr_meas m;
    wmr_ref r;
    wmr_real t[2], d[WMR_DIAG_SIZE];
    int i, status;
    for (i = 0; i < WMR_MEM_SIZE; ++i) mem_before[i] = (double)pair->ctl.mem[i];
    f.enc_R = (wmr_real)frame[0];
    f.enc_L = (wmr_real)frame[1];
    f.gyro = (wmr_real)frame[2];
    f.fix_x = (wmr_real)frame[3];
    f.fix_y = (wmr_real)frame[4];
    f.fix_theta = (wmr_real)frame[5];
    f.fix_valid = frame[6] != 0.0;
    status = wmr_estimator_step(&pair->est, &f, (wmr_real)dt, &m);
    if (status != 0) return status;
    seen[0] = (double)m.x_M;
    seen[1] = (double)m.y_M;
    seen[2] = (double)m.theta;
    seen[3] = (double)m.phidot_R;
    seen[4] = (double)m.phidot_L;
    r.x_D = (wmr_real)ref[0];
    r.y_D = (wmr_real)ref[1];
    r.xdot_D = (wmr_real)ref[2];
    r.ydot_D = (wmr_real)ref[3];
    status = wmr_controller_step_diag(&pair->ctl, &m, &r, (wmr_real)dt, t, d);
    tau[0] = (double)t[0];
    tau[1] = (double)t[1];
    for (i = 0; i < WMR_DIAG_SIZE; ++i) diag[i] = (double)d[i];
    return status;
}
