/* An external speed controller for the pmsm-bench CAN protocol (drivers/pmsm_bench.dbc), in C, free of I/O:
 * the frames in, the frames out. main.c puts it on a SocketCAN raw socket; the bench's tests drive the same
 * functions through ctypes. See README.md and docs/bench.md ("Judging an external controller"). */
#ifndef PMSM_CTRL_H
#define PMSM_CTRL_H

#include <stddef.h>
#include <stdint.h>

enum { CMD_HOST_COMMAND = 0x01, CMD_VOLTAGE = 0x02, CMD_SENSORS = 0x03, CMD_PLANT_STATUS = 0x10,
       CMD_CTRL_STATUS = 0x11, CMD_HEARTBEAT_PLANT = 0x1E, CMD_HEARTBEAT_CTRL = 0x1F };
enum { STATE_INIT = 0, STATE_DISABLED = 1, STATE_RUNNING = 2, STATE_FAULT = 3, STATE_STOPPED = 4 };
enum { HOST_ENABLE = 1, HOST_DISABLE = 2, HOST_CLEAR_FAULT = 3, HOST_SET_SPEED = 4, HOST_SELECT_CONTROLLER = 5 };
enum { FAULT_NONFINITE = 1 << 3, FAULT_RANGE = 1 << 4 };
/* ControllerKind PLUGIN: a controller that is not one of the bench's built-ins */
enum { KIND_PLUGIN = 2 };

typedef struct { uint32_t id; uint8_t len; uint8_t data[8]; } ctrl_frame;

/* the nominal machine (SI units) */
typedef struct { double n_p, R_s, L_d, L_q, psi_f, J, B, u_dc, i_max; } ctrl_machine;
/* bandwidths [rad/s]: speed loop, current loops, set-point prefilter; the modelled delay [samples] */
typedef struct { double speed_bandwidth, current_bandwidth, prefilter_bandwidth, delay_samples; } ctrl_gains;

typedef struct {
    /* law constants */
    double n_p, L_d, L_q, psi_f, u_max, i_max, kp_w, ki_w, b_a, kp_d, kp_q, ki_c, advance, wf, decay, ts;
    /* law state */
    double i_w, i_d_int, i_q_int, ref, ref_dot;
    int restart;
    /* node */
    int node_id, state, faults, counter_voltage, counter_status, counter_heartbeat, status_page;
    double setpoint, last_u_alpha, last_u_beta, next_heartbeat_s, next_status_s;
    int have_sensors;
    uint8_t last_sensors[8];
    uint32_t rx_ok, rx_crc, rx_dlc, rx_counter;
    /* the last accepted HOST_COMMAND counter (once one was): the next is sent as command_counter in the heartbeat */
    int command_seen, command_last;
} ctrl_node;

void ctrl_default_machine(ctrl_machine *m);
void ctrl_default_gains(ctrl_gains *g);
void ctrl_init(ctrl_node *n, int node_id, const ctrl_machine *m, const ctrl_gains *g, double ts);
/* one law step: measurement → (u_alpha, u_beta); returns 0, or -1 on a non-finite result */
int ctrl_law_step(ctrl_node *n, double i_a, double i_b, double theta_e, double omega_m, double omega_sp,
                  double *u_alpha, double *u_beta);
/* one received frame; writes at most max_out frames to `out` (the VOLTAGE answer), returns how many */
int ctrl_receive(ctrl_node *n, const ctrl_frame *in, ctrl_frame *out, int max_out);
/* the cyclic frames due at wall time now_s (HEARTBEAT_CTRL 10 Hz, CTRL_STATUS pages 0 and 4 at 50 Hz) */
int ctrl_poll(ctrl_node *n, double now_s, ctrl_frame *out, int max_out);
/* the E2E CRC-8 of a status or heartbeat frame (SAE J1850, poly 0x1D, start 0, over the data ID then bytes 1..len-1) */
uint8_t ctrl_crc(uint32_t frame_id, const uint8_t *data, int len);
/* the E2E CRC-16 of a SENSORS, VOLTAGE or HOST_COMMAND frame (CCITT-FALSE, poly 0x1021, start 0xFFFF, over the
   data ID, the 16-bit challenge little-endian (none when < 0), then data[2..len)) */
uint16_t ctrl_crc16(uint32_t frame_id, long challenge, const uint8_t *data, int len);
/* sizeof(ctrl_node), for bindings that allocate it (the bench's tests use ctypes) */
size_t ctrl_node_size(void);

#endif
