/* Processor-in-the-loop target program: the exported float32 controller on a Cortex-M4F
 * (QEMU mps2-an386). Written by wmr-codegen; `wmr-codegen pil` builds and drives it.
 *
 * The host runs the plant. Each sample it writes a request frame into the FIFO
 * "to_target.fifo" and reads the reply from "from_target.fifo", both opened through
 * semihosting in QEMU's working directory. Frames are little-endian, 4-byte fields:
 *   hello (once):  u32 magic "WMRP", u32 version, u32 sizeof(wmr_real), u32 WMR_MEM_SIZE,
 *                  u32 WMR_DIAG_SIZE, u32 sizeof(wmr_controller_state), u32 calibration
 *                  iterations, u32 their SysTick ticks, u32 ticks of WMR_OVERHEAD_REPS empty
 *                  timing windows, char[64] inputs hash, f32 mem[WMR_MEM_SIZE]
 *   request:       u32 command (1 step, 2 stop), f32 meas[5], f32 ref[4], f32 dt
 *   reply:         i32 status, u32 SysTick ticks of the step, u32 stack bytes used by the
 *                  step, f32 tau[2], f32 diag[WMR_DIAG_SIZE], f32 mem[WMR_MEM_SIZE] (after)
 * Built with -DWMR_PIL_RAW (version 5: the init frame carries the twelve wmr_est_params), the target runs the estimator firmware too
 * (wmr_estimator.h): the host sends the raw sensor frame, the target runs the estimator's
 * step and then the controller's on its measurement, and the sizeof(wmr_controller_state)
 * field of the hello frame holds both states' sizes:
 *   request:       u32 command (1 step, 2 stop, 3 init), f32 frame[7] (enc_R, enc_L, gyro,
 *                  fix_x, fix_y, fix_theta, fix_valid), f32 ref[4], f32 dt, f32 pad[3]; for
 *                  init, f32 pose0[3] and f32 params[12] (wmr_est_params, in order) in their place
 *   reply:         i32 status, u32 ticks of both steps, u32 stack bytes, u32 ticks of the
 *                  estimator's step, f32 tau[2], f32 diag[WMR_DIAG_SIZE], f32 mem[WMR_MEM_SIZE],
 *                  f32 meas[5] (what the controller saw)
 *
 * Instructions are counted with SysTick on the processor clock: under -icount shift=0 QEMU
 * retires one instruction per virtual nanosecond and SysTick ticks at 25 MHz, so one tick
 * is 40 instructions; the calibration loop (2 instructions per iteration) measures that
 * ratio instead of assuming it. The stack is measured by painting WMR_PAINT_BYTES below
 * the caller's stack pointer before every step and finding the deepest overwritten word.
 */
#include <stdint.h>
#include <string.h>

#include "wmr_controller.h"
#ifdef WMR_PIL_RAW
#include "wmr_estimator.h"
#endif

#ifndef WMR_USE_FLOAT
#error "the PIL target runs the float32 controller: build with -DWMR_USE_FLOAT"
#endif

#define SYST_CSR (*(volatile uint32_t*)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t*)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t*)0xE000E018u)
#define WMR_MAGIC 0x50524D57u /* "WMRP" */
#define WMR_CAL_ITERS 100000u
#define WMR_OVERHEAD_REPS 1000u
#define WMR_PAINT_BYTES 4096u
#define WMR_PAINT 0xA5C3E10Fu
#ifdef WMR_PIL_RAW
#define WMR_VERSION 5u
#define WMR_REQ_SIZE (4 * 16) /* the init frame's command and 3 + 12 values; a step's 1 + 12 and a pad */
#define WMR_REPLY_SIZE (4 * (4 + 2 + WMR_DIAG_SIZE + WMR_MEM_SIZE + 5))
#else
#define WMR_VERSION 1u
#define WMR_REQ_SIZE (4 * 11)
#define WMR_REPLY_SIZE (4 * (3 + 2 + WMR_DIAG_SIZE + WMR_MEM_SIZE))
#endif
#define WMR_HELLO_SIZE (4 * 9 + 64 + 4 * WMR_MEM_SIZE)

void wmr_pil_exit(int code);

static wmr_controller_state ctl; /* caller-owned controller memory, in .bss */
#ifdef WMR_PIL_RAW
static wmr_estimator_state est; /* caller-owned estimator memory, in .bss */
#endif
static unsigned char frame[WMR_HELLO_SIZE > WMR_REPLY_SIZE ? WMR_HELLO_SIZE : WMR_REPLY_SIZE];

static int semihost(int op, void* arg) {
    register int r0 __asm__("r0") = op;
    register void* r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void wmr_pil_exit(int code) {
    uint32_t block[2];
    block[0] = 0x20026u; /* ADP_Stopped_ApplicationExit */
    block[1] = (uint32_t)code;
    semihost(0x20, block); /* SYS_EXIT_EXTENDED */
    for (;;) {
    }
}

static int open_file(const char* name, int mode) {
    uint32_t block[3];
    block[0] = (uint32_t)(uintptr_t)name;
    block[1] = (uint32_t)mode;
    block[2] = (uint32_t)strlen(name);
    return semihost(0x01, block); /* SYS_OPEN */
}

/* SYS_READ and SYS_WRITE return the number of bytes NOT transferred; a FIFO may return short. */
static void read_all(int fd, unsigned char* buf, uint32_t len) {
    while (len > 0) {
        uint32_t block[3];
        int left;
        block[0] = (uint32_t)fd;
        block[1] = (uint32_t)(uintptr_t)buf;
        block[2] = len;
        left = semihost(0x06, block);
        if (left < 0 || (uint32_t)left == len) {
            wmr_pil_exit(5); /* host closed the link */
        }
        buf += len - (uint32_t)left;
        len = (uint32_t)left;
    }
}

static void write_all(int fd, const unsigned char* buf, uint32_t len) {
    uint32_t block[3];
    block[0] = (uint32_t)fd;
    block[1] = (uint32_t)(uintptr_t)buf;
    block[2] = len;
    if (semihost(0x05, block) != 0) {
        wmr_pil_exit(6);
    }
}

static unsigned char* put_u32(unsigned char* p, uint32_t v) {
    memcpy(p, &v, 4);
    return p + 4;
}

static unsigned char* put_f32(unsigned char* p, float v) {
    memcpy(p, &v, 4);
    return p + 4;
}

static float get_f32(const unsigned char* p) {
    float v;
    memcpy(&v, p, 4);
    return v;
}

static uint32_t read_sp(void) {
    uint32_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

static uint32_t calibrate(uint32_t iters) {
    uint32_t t0 = SYST_CVR;
    uint32_t t1;
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(iters) : : "cc");
    t1 = SYST_CVR;
    return (t0 - t1) & 0xFFFFFFu;
}

static uint32_t timing_overhead(void) {
    uint32_t total = 0, k;
    for (k = 0; k < WMR_OVERHEAD_REPS; ++k) {
        uint32_t t0 = SYST_CVR;
        uint32_t t1 = SYST_CVR;
        total += (t0 - t1) & 0xFFFFFFu;
    }
    return total;
}

#ifdef WMR_PIL_RAW
/* One timed, stack-measured sample: the estimator's step, then the controller's. noinline: its
 * own frame is above the painted area. */
__attribute__((noinline)) static int measured_raw_step(const wmr_est_frame* f, const wmr_ref* r, wmr_real dt, wmr_real* tau,
                                                       wmr_real* diag, wmr_meas* m, uint32_t* ticks, uint32_t* est_ticks,
                                                       uint32_t* stack) {
    volatile uint32_t* const top = (volatile uint32_t*)(uintptr_t)read_sp();
    volatile uint32_t* const bottom = top - WMR_PAINT_BYTES / 4;
    volatile uint32_t* p;
    uint32_t t0, t1, t2;
    int status;
    for (p = bottom; p < top; ++p) {
        *p = WMR_PAINT;
    }
    t0 = SYST_CVR;
    status = wmr_estimator_step(&est, f, dt, m);
    t1 = SYST_CVR;
    if (status == 0) {
        status = wmr_controller_step_diag(&ctl, m, r, dt, tau, diag);
    } else {
        tau[0] = (wmr_real)WMR_SAFE_TAU;
        tau[1] = (wmr_real)WMR_SAFE_TAU;
    }
    t2 = SYST_CVR;
    for (p = bottom; p < top && *p == WMR_PAINT; ++p) {
    }
    *ticks = (t0 - t2) & 0xFFFFFFu;
    *est_ticks = (t0 - t1) & 0xFFFFFFu;
    *stack = (uint32_t)((uintptr_t)top - (uintptr_t)p);
    return status;
}
#endif

/* One timed, stack-measured step. noinline: its own frame is above the painted area. */
__attribute__((unused, noinline)) static int measured_step(const wmr_meas* m, const wmr_ref* r, wmr_real dt, wmr_real* tau,
                                                   wmr_real* diag, uint32_t* ticks, uint32_t* stack) {
    volatile uint32_t* const top = (volatile uint32_t*)(uintptr_t)read_sp();
    volatile uint32_t* const bottom = top - WMR_PAINT_BYTES / 4;
    volatile uint32_t* p;
    uint32_t t0, t1;
    int status;
    for (p = bottom; p < top; ++p) {
        *p = WMR_PAINT;
    }
    t0 = SYST_CVR;
    status = wmr_controller_step_diag(&ctl, m, r, dt, tau, diag);
    t1 = SYST_CVR;
    for (p = bottom; p < top && *p == WMR_PAINT; ++p) {
    }
    *ticks = (t0 - t1) & 0xFFFFFFu;
    *stack = (uint32_t)((uintptr_t)top - (uintptr_t)p);
    return status;
}

int main(void) {
    unsigned char req[WMR_REQ_SIZE];
    unsigned char* p;
    const char* hash = wmr_controller_inputs_hash();
    int in, out, i;
    uint32_t cal;
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = 5u; /* enable, processor clock, no interrupt: nothing else touches the stack */
    cal = calibrate(WMR_CAL_ITERS);
    wmr_controller_init(&ctl);
    /* The host opens both FIFOs read-write, so these opens do not block. */
    in = open_file("to_target.fifo", 1);   /* "rb" */
    out = open_file("from_target.fifo", 5); /* "wb" */
    if (in < 0 || out < 0) {
        return 4;
    }
    p = frame;
    p = put_u32(p, WMR_MAGIC);
    p = put_u32(p, WMR_VERSION);
    p = put_u32(p, (uint32_t)sizeof(wmr_real));
    p = put_u32(p, WMR_MEM_SIZE);
    p = put_u32(p, WMR_DIAG_SIZE);
#ifdef WMR_PIL_RAW
    p = put_u32(p, (uint32_t)(sizeof(wmr_controller_state) + sizeof(wmr_estimator_state)));
#else
    p = put_u32(p, (uint32_t)sizeof(wmr_controller_state));
#endif
    p = put_u32(p, WMR_CAL_ITERS);
    p = put_u32(p, cal);
    p = put_u32(p, timing_overhead());
    memset(p, 0, 64);
    memcpy(p, hash, strlen(hash) < 64 ? strlen(hash) : 64);
    p += 64;
    for (i = 0; i < WMR_MEM_SIZE; ++i) {
        p = put_f32(p, ctl.mem[i]);
    }
    write_all(out, frame, (uint32_t)(p - frame));
    for (;;) {
        wmr_meas m;
        wmr_ref r;
        wmr_real dt, tau[2], diag[WMR_DIAG_SIZE];
        uint32_t cmd, ticks, stack;
        int status;
        read_all(in, req, WMR_REQ_SIZE);
        memcpy(&cmd, req, 4);
#ifdef WMR_PIL_RAW
        if (cmd == 3u) {
            wmr_real pose[3];
            wmr_est_params ep;
            for (i = 0; i < 3; ++i) {
                pose[i] = get_f32(req + 4 + 4 * i);
            }
            ep.encoder_sigma = get_f32(req + 16);
            ep.gyro_density = get_f32(req + 20);
            ep.fix_position_sigma = get_f32(req + 24);
            ep.fix_heading_sigma = get_f32(req + 28);
            ep.q_bias = get_f32(req + 32);
            ep.q_slip = get_f32(req + 36);
            ep.q_lateral = get_f32(req + 40);
            ep.q_slip_rate = get_f32(req + 44);
            ep.output_gain = get_f32(req + 48);
            ep.wheel_bandwidth = get_f32(req + 52);
            ep.innovation_gate = get_f32(req + 56);
            ep.reset_after = get_f32(req + 60);
            memset(frame, 0, WMR_REPLY_SIZE);
            p = put_u32(frame, (uint32_t)wmr_estimator_init(&est, pose, &ep));
            write_all(out, frame, WMR_REPLY_SIZE);
            continue;
        }
        if (cmd == 1u) {
            wmr_est_frame f;
            uint32_t est_ticks;
            f.enc_R = get_f32(req + 4); f.enc_L = get_f32(req + 8); f.gyro = get_f32(req + 12);
            f.fix_x = get_f32(req + 16); f.fix_y = get_f32(req + 20); f.fix_theta = get_f32(req + 24);
            f.fix_valid = get_f32(req + 28) != 0.0f;
            r.x_D = get_f32(req + 32); r.y_D = get_f32(req + 36);
            r.xdot_D = get_f32(req + 40); r.ydot_D = get_f32(req + 44);
            dt = get_f32(req + 48);
            memset(&m, 0, sizeof m);
            memset(diag, 0, sizeof diag);
            status = measured_raw_step(&f, &r, dt, tau, diag, &m, &ticks, &est_ticks, &stack);
            p = frame;
            p = put_u32(p, (uint32_t)status);
            p = put_u32(p, ticks);
            p = put_u32(p, stack);
            p = put_u32(p, est_ticks);
            p = put_f32(p, tau[0]);
            p = put_f32(p, tau[1]);
            for (i = 0; i < WMR_DIAG_SIZE; ++i) {
                p = put_f32(p, diag[i]);
            }
            for (i = 0; i < WMR_MEM_SIZE; ++i) {
                p = put_f32(p, ctl.mem[i]);
            }
            p = put_f32(p, m.x_M); p = put_f32(p, m.y_M); p = put_f32(p, m.theta);
            p = put_f32(p, m.phidot_R); p = put_f32(p, m.phidot_L);
            write_all(out, frame, (uint32_t)(p - frame));
            continue;
        }
#endif
        if (cmd != 1u) {
            return cmd == 2u ? 0 : 7;
        }
        m.x_M = get_f32(req + 4); m.y_M = get_f32(req + 8); m.theta = get_f32(req + 12);
        m.phidot_R = get_f32(req + 16); m.phidot_L = get_f32(req + 20);
        r.x_D = get_f32(req + 24); r.y_D = get_f32(req + 28);
        r.xdot_D = get_f32(req + 32); r.ydot_D = get_f32(req + 36);
        dt = get_f32(req + 40);
        status = measured_step(&m, &r, dt, tau, diag, &ticks, &stack);
        p = frame;
        p = put_u32(p, (uint32_t)status);
        p = put_u32(p, ticks);
        p = put_u32(p, stack);
        p = put_f32(p, tau[0]);
        p = put_f32(p, tau[1]);
        for (i = 0; i < WMR_DIAG_SIZE; ++i) {
            p = put_f32(p, diag[i]);
        }
        for (i = 0; i < WMR_MEM_SIZE; ++i) {
            p = put_f32(p, ctl.mem[i]);
        }
        write_all(out, frame, (uint32_t)(p - frame));
    }
}
