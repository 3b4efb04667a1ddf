/* Host example: drive the generated controller against a crude wheel model.
 * Build: make && ./example   (or ./example_float). Not part of the firmware. */
#include <math.h>
#include <stdio.h>

#include "wmr_controller.h"

int main(void) {
    wmr_controller_state ctl; /* caller-owned: put it where your firmware wants */
    wmr_meas meas = {0};
    wmr_ref ref = {0};
    wmr_real tau[2];
    const wmr_real dt = (wmr_real)0.001;
    const wmr_real inertia = (wmr_real)1.3; /* roughly M_11 of Table 1 */
    int k;
    wmr_controller_init(&ctl);
    for (k = 0; k < 2000; ++k) {
        const wmr_real t = (wmr_real)k * dt;
        wmr_real speed;
        ref.x_D = (wmr_real)4.0 + (wmr_real)0.4 * t; /* the line (32) */
        ref.y_D = (wmr_real)-0.5 + (wmr_real)0.3 * t;
        ref.xdot_D = (wmr_real)0.4;
        ref.ydot_D = (wmr_real)0.3;
        if (wmr_controller_step(&ctl, &meas, &ref, dt, tau) != 0) {
            return 1;
        }
        /* A crude plant: each wheel is an inertia, the pose follows the no-slip kinematics. */
        meas.phidot_R += dt * tau[0] / inertia;
        meas.phidot_L += dt * tau[1] / inertia;
        speed = (wmr_real)0.075 * (meas.phidot_R + meas.phidot_L);
        meas.x_M += dt * speed * (wmr_real)cos((double)meas.theta);
        meas.y_M += dt * speed * (wmr_real)sin((double)meas.theta);
        meas.theta += dt * (wmr_real)0.25 * (meas.phidot_R - meas.phidot_L);
        if (k % 500 == 0) {
            printf("t=%5.3f  tau=[%9.4f %9.4f]\n", (double)t, (double)tau[0], (double)tau[1]);
        }
    }
    printf("real size %d, inputs %s\n", wmr_controller_real_size(), wmr_controller_inputs_hash());
    return 0;
}
