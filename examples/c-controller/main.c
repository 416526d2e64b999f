/* pmsm-c-controller: the controller of pmsm_ctrl.c on a SocketCAN raw socket, answering the bench's plant.
 *   pmsm-c-controller [-i IFACE] [-n NODE_ID] [-t TS_S]      (defaults: vcan0, 1, 0.001)
 * Starts DISABLED; HOST_COMMAND ENABLE / DISABLE / CLEAR_FAULT / SET_SPEED steer it (`pmsm-bench judge` does).
 * SIGINT/SIGTERM: a last HEARTBEAT_CTRL with state STOPPED, exit 0. */
#include "pmsm_ctrl.h"

#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

static volatile sig_atomic_t stop;

static void on_signal(int signum) { (void)signum; stop = 1; }

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int send_frame(int fd, const ctrl_frame *f) {
    struct can_frame frame;
    memset(&frame, 0, sizeof frame);
    frame.can_id = f->id;
    frame.can_dlc = f->len;
    memcpy(frame.data, f->data, f->len);
    if (write(fd, &frame, sizeof frame) != (ssize_t)sizeof frame) {
        if (errno == ENOBUFS || errno == EAGAIN) return 0; /* queue full: the frame is lost, as on a bus */
        perror("pmsm-c-controller: write");
        return -1;
    }
    return 0;
}

static int usage(const char *argv0) {
    fprintf(stderr, "usage: %s [-i IFACE] [-n NODE_ID 0..63] [-t TS_S]\n", argv0);
    return 2;
}

int main(int argc, char **argv) {
    const char *ifname = "vcan0";
    int node_id = 1, opt;
    double ts = 0.001;
    while ((opt = getopt(argc, argv, "i:n:t:h")) != -1) {
        if (opt == 'i') ifname = optarg;
        else if (opt == 'n') node_id = atoi(optarg);
        else if (opt == 't') ts = atof(optarg);
        else return usage(argv[0]);
    }
    if (node_id < 0 || node_id > 63 || !(ts >= 1e-4 && ts <= 0.01)) return usage(argv[0]);

    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) { perror("pmsm-c-controller: socket(PF_CAN)"); return 1; }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, ifname, IFNAMSIZ - 1);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) { fprintf(stderr, "pmsm-c-controller: no CAN interface %s\n", ifname); return 1; }
    struct can_filter filters[2] = {{((uint32_t)node_id << 5) | CMD_SENSORS, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG},
                                    {((uint32_t)node_id << 5) | CMD_HOST_COMMAND, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG}};
    setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters, sizeof filters);
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) { perror("pmsm-c-controller: bind"); return 1; }

    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    ctrl_machine machine;
    ctrl_gains gains;
    ctrl_default_machine(&machine);
    ctrl_default_gains(&gains);
    static ctrl_node node;
    ctrl_init(&node, node_id, &machine, &gains, ts);
    fprintf(stderr, "pmsm-c-controller: on %s, node %d, ts %g s, DISABLED until ENABLE\n", ifname, node_id, ts);

    ctrl_frame out[2];
    struct pollfd pfd = {fd, POLLIN, 0};
    while (!stop) {
        int n = ctrl_poll(&node, now_s(), out, 2);
        for (int i = 0; i < n; i++) if (send_frame(fd, &out[i])) return 1;
        if (poll(&pfd, 1, 5) < 0) { if (errno == EINTR) continue; perror("pmsm-c-controller: poll"); return 1; }
        if (!(pfd.revents & POLLIN)) continue;
        struct can_frame frame;
        if (read(fd, &frame, sizeof frame) != (ssize_t)sizeof frame) continue;
        if (frame.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) continue;
        ctrl_frame in = {frame.can_id & CAN_SFF_MASK, frame.can_dlc, {0}};
        memcpy(in.data, frame.data, frame.can_dlc > 8 ? 8 : frame.can_dlc);
        n = ctrl_receive(&node, &in, out, 2);
        for (int i = 0; i < n; i++) if (send_frame(fd, &out[i])) return 1;
    }
    node.state = STATE_STOPPED;
    node.next_heartbeat_s = 0.0;
    int n = ctrl_poll(&node, now_s(), out, 1);
    for (int i = 0; i < n; i++) send_frame(fd, &out[i]);
    close(fd);
    return 0;
}
