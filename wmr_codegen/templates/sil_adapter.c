/* wmr-codegen: the exported controller behind the loop's controller port, in double.
 * Compiled with wmr_controller.c into the SIL library (wmr_codegen.cbuild); the stages
 * driver (sil_driver.c) calls it once a sample through a function pointer. */
#include "wmr_controller.h"

int wmr_sil_controller(void* user, const double* meas, const double* ref, double dt, double* tau,
                       double* diag, double* mem_before, double* seen);

int wmr_sil_controller(void* user, const double* meas, const double* ref, double dt, double* tau,
                       double* diag, double* mem_before, double* seen)
{
    wmr_controller_state* state = (wmr_controller_state*)user;
    wmr_meas m;
    wmr_ref r;
    wmr_real t[2], d[WMR_DIAG_SIZE];
    int i, status;
    for (i = 0; i < WMR_MEM_SIZE; ++i) mem_before[i] = (double)state->mem[i];
    for (i = 0; i < 5; ++i) seen[i] = meas[i];
    m.x_M = (wmr_real)meas[0];
    m.y_M = (wmr_real)meas[1];
    m.theta = (wmr_real)meas[2];
    m.phidot_R = (wmr_real)meas[3];
    m.phidot_L = (wmr_real)meas[4];
    r.x_D = (wmr_real)ref[0];
    r.y_D = (wmr_real)ref[1];
    r.xdot_D = (wmr_real)ref[2];
    r.ydot_D = (wmr_real)ref[3];
    status = wmr_controller_step_diag(state, &m, &r, (wmr_real)dt, t, d);
    tau[0] = (double)t[0];
    tau[1] = (double)t[1];
    for (i = 0; i < WMR_DIAG_SIZE; ++i) diag[i] = (double)d[i];
    return status;
}
