/* Speed PI with active damping over internal-model current PIs (the law of examples/pmsm-bench-example-law,
 * Harnefors 2002), behind the bench's CAN protocol. With g1 = 1.5 n_p psi_f / J, e = w_ref - w:
 *   i_q* = clamp(kp e + I_w - b_a w, +-i_max)     kp = a_s/g1, ki = a_s^2/g1, b_a = (a_s - B/J)/g1
 *   u_d = a_c L_d (0 - i_d) + I_d - w_e L_q i_q,   u_q = a_c L_q (i_q* - i_q) + I_q + w_e (L_d i_d + psi_f)
 *   |u_dq| <= u_dc/sqrt(3) (d axis first), inverse Park at theta_e + (D + 1/2) w_e T
 * The set-point (HOST_COMMAND SET_SPEED) passes the bench's prefilter, a critically damped pair at w_f,
 * discretised exactly: x = ref - sp, c = ref' + w_f x; ref = sp + (x + c T) e^(-w_f T), ref' = (ref' - w_f c T) e^(-w_f T). */
#include "pmsm_ctrl.h"

#include <math.h>
#include <string.h>

static uint8_t crc_table[256];
static uint16_t crc16_table[256];
static int crc_ready;

static void crc_init(void) {
    for (int b = 0; b < 256; b++) {
        uint8_t reg = (uint8_t)b;
        for (int i = 0; i < 8; i++) reg = (reg & 0x80) ? (uint8_t)((reg << 1) ^ 0x1D) : (uint8_t)(reg << 1);
        crc_table[b] = reg;
        uint16_t reg16 = (uint16_t)(b << 8);
        for (int i = 0; i < 8; i++) reg16 = (reg16 & 0x8000) ? (uint16_t)((reg16 << 1) ^ 0x1021) : (uint16_t)(reg16 << 1);
        crc16_table[b] = reg16;
    }
    crc_ready = 1;
}

uint8_t ctrl_crc(uint32_t frame_id, const uint8_t *data, int len) {
    if (!crc_ready) crc_init();
    uint8_t crc = crc_table[0 ^ (frame_id & 0xFF)];
    crc = crc_table[crc ^ ((frame_id >> 8) & 0xFF)];
    for (int i = 1; i < len; i++) crc = crc_table[crc ^ data[i]];
    return crc;
}

static uint16_t crc16_step(uint16_t crc, uint8_t byte) {
    return (uint16_t)((uint16_t)(crc << 8) ^ crc16_table[(crc >> 8) ^ byte]);
}

uint16_t ctrl_crc16(uint32_t frame_id, long challenge, const uint8_t *data, int len) {
    if (!crc_ready) crc_init();
    uint16_t crc = crc16_step(0xFFFF, (uint8_t)(frame_id & 0xFF));
    crc = crc16_step(crc, (uint8_t)((frame_id >> 8) & 0xFF));
    if (challenge >= 0) {  /* not sent: the receiver knows it */
        crc = crc16_step(crc, (uint8_t)(challenge & 0xFF));
        crc = crc16_step(crc, (uint8_t)((challenge >> 8) & 0xFF));
    }
    for (int i = 2; i < len; i++) crc = crc16_step(crc, data[i]);
    return crc;
}

static uint64_t load(const uint8_t *d, int len) {
    uint64_t w = 0;
    for (int i = len - 1; i >= 0; i--) w = (w << 8) | d[i];
    return w;
}

static long bits_signed(uint64_t w, int shift, int length) {
    long v = (long)((w >> shift) & ((1ULL << length) - 1));
    return v >= (1L << (length - 1)) ? v - (1L << length) : v;
}

static unsigned long bits(uint64_t w, int shift, int length) { return (unsigned long)((w >> shift) & ((1ULL << length) - 1)); }

static void fill(ctrl_frame *f, uint32_t id, int len, uint64_t w) {
    f->id = id;
    f->len = (uint8_t)len;
    for (int i = 0; i < len; i++) f->data[i] = (uint8_t)(w >> (8 * i));
}

/* a frame with a CRC-16 in bytes 0..1 (SENSORS, VOLTAGE, HOST_COMMAND), over the challenge when >= 0 */
static void finish16(ctrl_frame *f, uint32_t id, int len, uint64_t w, long challenge) {
    fill(f, id, len, w);
    uint16_t crc = ctrl_crc16(id, challenge, f->data, len);
    f->data[0] = (uint8_t)(crc & 0xFF);
    f->data[1] = (uint8_t)(crc >> 8);
}

/* a frame with a CRC-8 in byte 0 (status pages, heartbeats) */
static void finish(ctrl_frame *f, uint32_t id, int len, uint64_t w) {
    fill(f, id, len, w);
    f->data[0] = ctrl_crc(id, f->data, len);
}

static uint32_t frame_id(const ctrl_node *n, int cmd) { return ((uint32_t)n->node_id << 5) | (uint32_t)cmd; }

/* a signed field of `length` bits, value/scale rounded half to even as the bench's codec does; -1 if out of range */
static int put_signed(uint64_t *w, double value, double scale, int shift, int length) {
    double raw = nearbyint(value / scale);
    double lim = (double)(1L << (length - 1));
    if (!(raw >= -lim && raw <= lim - 1.0)) return -1;
    *w |= ((uint64_t)(long)raw & ((1ULL << length) - 1)) << shift;
    return 0;
}

void ctrl_default_machine(ctrl_machine *m) {
    /* the bench's default 2.2-kW IPMSM (plant_emulator/params.py::default_pmsm) */
    m->n_p = 3.0; m->R_s = 3.6; m->L_d = 0.036; m->L_q = 0.051; m->psi_f = 0.545; m->J = 0.015;
    m->B = 0.01 * 2200.0 / pow(2.0 * M_PI * 1500.0 / 60.0, 2.0); m->u_dc = 540.0; m->i_max = 9.12;
}

void ctrl_default_gains(ctrl_gains *g) {
    g->speed_bandwidth = 40.0; g->current_bandwidth = 300.0; g->prefilter_bandwidth = 20.0; g->delay_samples = 1.0;
}

static void law_reset(ctrl_node *n) {
    n->i_w = n->i_d_int = n->i_q_int = 0.0;
    n->restart = 1;
}

void ctrl_init(ctrl_node *n, int node_id, const ctrl_machine *m, const ctrl_gains *g, double ts) {
    memset(n, 0, sizeof *n);
    double g1 = 1.5 * m->n_p * m->psi_f / m->J, a_s = g->speed_bandwidth, a_c = g->current_bandwidth;
    n->n_p = m->n_p; n->L_d = m->L_d; n->L_q = m->L_q; n->psi_f = m->psi_f;
    n->u_max = m->u_dc / sqrt(3.0); n->i_max = m->i_max;
    n->kp_w = a_s / g1; n->ki_w = a_s * a_s / g1; n->b_a = (a_s - m->B / m->J) / g1;
    n->kp_d = a_c * m->L_d; n->kp_q = a_c * m->L_q; n->ki_c = a_c * m->R_s;
    n->advance = g->delay_samples + 0.5;
    n->wf = g->prefilter_bandwidth; n->decay = exp(-g->prefilter_bandwidth * ts); n->ts = ts;
    n->node_id = node_id; n->state = STATE_DISABLED;
    law_reset(n);
}

int ctrl_law_step(ctrl_node *n, double i_a, double i_b, double theta_e, double omega_m, double omega_sp,
                  double *u_alpha, double *u_beta) {
    double ts = n->ts;
    if (n->restart) { n->ref = omega_m; n->ref_dot = 0.0; n->restart = 0; }
    double x = n->ref - omega_sp, c_t = (n->ref_dot + n->wf * x) * ts;
    n->ref = omega_sp + (x + c_t) * n->decay;
    n->ref_dot = (n->ref_dot - n->wf * c_t) * n->decay;

    double i_al = i_a, i_be = (i_a + 2.0 * i_b) * (1.0 / sqrt(3.0));   /* Clarke (amplitude-invariant) */
    double c = cos(theta_e), s = sin(theta_e);
    double i_d = c * i_al + s * i_be, i_q = -s * i_al + c * i_be;       /* Park */
    double omega_e = n->n_p * omega_m;

    double e_w = n->ref - omega_m;
    double i_q_raw = n->kp_w * e_w + n->i_w - n->b_a * omega_m;
    double i_q_ref = fmax(-n->i_max, fmin(n->i_max, i_q_raw));
    n->i_w += ts * (n->ki_w * e_w + (n->ki_w / n->kp_w) * (i_q_ref - i_q_raw));

    double e_d = -i_d, e_q = i_q_ref - i_q;
    double u_d_raw = n->kp_d * e_d + n->i_d_int - omega_e * n->L_q * i_q;
    double u_q_raw = n->kp_q * e_q + n->i_q_int + omega_e * (n->L_d * i_d + n->psi_f);
    double u_d = fmax(-n->u_max, fmin(n->u_max, u_d_raw));               /* the disc, d axis first */
    double q_room = sqrt(fmax(0.0, n->u_max * n->u_max - u_d * u_d));
    double u_q = fmax(-q_room, fmin(q_room, u_q_raw));
    n->i_d_int += ts * n->ki_c * (e_d + (u_d - u_d_raw) / n->kp_d);
    n->i_q_int += ts * n->ki_c * (e_q + (u_q - u_q_raw) / n->kp_q);

    double angle = theta_e + n->advance * omega_e * ts;
    c = cos(angle); s = sin(angle);
    *u_alpha = c * u_d - s * u_q;                                        /* inverse Park */
    *u_beta = s * u_d + c * u_q;
    return isfinite(*u_alpha) && isfinite(*u_beta) && isfinite(n->i_w + n->i_d_int + n->i_q_int) ? 0 : -1;
}

/* VOLTAGE answering the SENSORS frame in n->last_sensors: its CRC also covers that frame's CRC (the
   challenge), which binds the answer to the period it answers (docs/protocol.md, E2E) */
static int voltage_frame(ctrl_node *n, int seq, double u_alpha, double u_beta, ctrl_frame *out) {
    uint64_t w = ((uint64_t)(n->counter_voltage & 0xF) << 16) | ((uint64_t)(seq & 0xF) << 20);
    if (put_signed(&w, u_alpha, 0.02, 24, 16) || put_signed(&w, u_beta, 0.02, 40, 16)) return -1;
    n->counter_voltage = (n->counter_voltage + 1) & 0xF;
    finish16(out, frame_id(n, CMD_VOLTAGE), 8, w, (long)n->last_sensors[0] | (long)n->last_sensors[1] << 8);
    return 0;
}

static void host_command(ctrl_node *n, uint64_t w) {
    int counter = (int)bits(w, 16, 4);
    if (n->command_seen) {  /* the bench's counter window: 1..3 on from the last accepted, never a copy */
        int delta = (counter - n->command_last) & 0xF;
        if (delta < 1 || delta > 3) { n->rx_counter++; return; }
    }
    n->command_seen = 1;
    n->command_last = counter;
    int command = (int)bits(w, 20, 4);
    if (command == HOST_ENABLE && n->state == STATE_DISABLED) {
        law_reset(n);
        n->state = STATE_RUNNING;
    } else if (command == HOST_DISABLE && n->state == STATE_RUNNING) {
        n->state = STATE_DISABLED;
    } else if (command == HOST_CLEAR_FAULT && n->state == STATE_FAULT) {
        n->state = STATE_DISABLED;
        n->faults = 0;
    } else if (command == HOST_SET_SPEED) {
        n->setpoint = (double)bits_signed(w, 32, 16) * 0.01;
    }
}

static int receive_frame(ctrl_node *n, const ctrl_frame *in, ctrl_frame *out, int max_out);

/* one received frame; a state change it causes makes the next ctrl_poll send the heartbeat at once (as the
   bench's own controller node does): the plant gates its inverter on the controller's heartbeat, so a RUNNING
   heard 100 ms late would let the law wind up against a motor held at 0 V */
int ctrl_receive(ctrl_node *n, const ctrl_frame *in, ctrl_frame *out, int max_out) {
    int state = n->state;
    int count = receive_frame(n, in, out, max_out);
    if (n->state != state) n->next_heartbeat_s = 0.0;
    return count;
}

static int receive_frame(ctrl_node *n, const ctrl_frame *in, ctrl_frame *out, int max_out) {
    static const int lengths[32] = {[CMD_HOST_COMMAND] = 6, [CMD_SENSORS] = 8};
    if ((in->id >> 5) != (uint32_t)n->node_id) return 0;
    int cmd = (int)(in->id & 0x1F);
    if (cmd != CMD_HOST_COMMAND && cmd != CMD_SENSORS) return 0;
    if (in->len != lengths[cmd]) { n->rx_dlc++; return 0; }
    if (ctrl_crc16(in->id, -1, in->data, in->len) != (in->data[0] | in->data[1] << 8)) { n->rx_crc++; return 0; }
    n->rx_ok++;
    uint64_t w = load(in->data, in->len);
    if (cmd == CMD_HOST_COMMAND) { host_command(n, w); return 0; }
    if (max_out < 1) return 0;
    int seq = (int)bits(w, 16, 4);
    if (n->have_sensors && memcmp(in->data, n->last_sensors, 8) == 0)  /* the same SENSORS again (lockstep hand-shake) */
        return voltage_frame(n, seq, n->last_u_alpha, n->last_u_beta, out) == 0;
    memcpy(n->last_sensors, in->data, 8);
    n->have_sensors = 1;
    double u_alpha = 0.0, u_beta = 0.0;
    if (n->state == STATE_RUNNING) {
        double i_a = bits_signed(w, 20, 11) * 0.02, i_b = bits_signed(w, 31, 11) * 0.02;
        double theta_e = bits(w, 42, 10) * 0.006135923151542565, omega_m = bits_signed(w, 52, 12) * 0.125;
        if (ctrl_law_step(n, i_a, i_b, theta_e, omega_m, n->setpoint, &u_alpha, &u_beta) != 0) {
            n->state = STATE_FAULT;
            n->faults |= FAULT_NONFINITE;
            u_alpha = u_beta = 0.0;
        }
    }
    if (voltage_frame(n, seq, u_alpha, u_beta, out) != 0) {       /* beyond the wire's range: FAULT, 0 V */
        n->state = STATE_FAULT;
        n->faults |= FAULT_RANGE;
        u_alpha = u_beta = 0.0;
        voltage_frame(n, seq, 0.0, 0.0, out);
    }
    n->last_u_alpha = u_alpha;
    n->last_u_beta = u_beta;
    return 1;
}

int ctrl_poll(ctrl_node *n, double now_s, ctrl_frame *out, int max_out) {
    int count = 0;
    if (count < max_out && now_s >= n->next_heartbeat_s) {
        uint64_t w = ((uint64_t)(n->counter_heartbeat & 0xF) << 8) | ((uint64_t)n->state << 12)
                     | ((uint64_t)(n->faults & 0xFFF) << 16) | ((uint64_t)(n->command_seen ? (n->command_last + 1) & 0xF : 0) << 28);
        n->counter_heartbeat = (n->counter_heartbeat + 1) & 0xF;
        finish(&out[count++], frame_id(n, CMD_HEARTBEAT_CTRL), 4, w);
        n->next_heartbeat_s = now_s + 0.1;
    }
    if (count < max_out && now_s >= n->next_status_s) {
        int page = n->status_page ? 4 : 0;
        uint64_t w = ((uint64_t)(n->counter_status & 0xF) << 8) | ((uint64_t)page << 12);
        if (page == 0) {
            w |= ((uint64_t)n->state << 16) | ((uint64_t)(n->faults & 0xFFF) << 20);
        } else {
            w |= (uint64_t)KIND_PLUGIN << 16;
            put_signed(&w, fmax(-327.68, fmin(327.67, n->setpoint)), 0.01, 24, 16);
        }
        n->counter_status = (n->counter_status + 1) & 0xF;
        n->status_page ^= 1;
        finish(&out[count++], frame_id(n, CMD_CTRL_STATUS), 8, w);
        n->next_status_s = now_s + 0.02;
    }
    return count;
}

size_t ctrl_node_size(void) { return sizeof(ctrl_node); }
