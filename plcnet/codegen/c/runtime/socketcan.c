/* `PROGRAM --channel vcan0`: the controller on a SocketCAN bus. Scans at start + k*cycle on
 * clock_nanosleep(TIMER_ABSTIME), a kernel acceptance filter (CAN_RAW_FILTER) for exactly the
 * frames the node reads, heartbeats at their period, overruns counted, a clean exit on SIGTERM. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "lockstep.h"

static volatile sig_atomic_t stopping = 0;

static void on_term(int signum) {
    (void)signum;
    stopping = 1;
}

typedef struct {
    int fd;
    unsigned long failed_sends;
} bus_ctx;

static void bus_frame(void *ctx, double t, uint32_t id, const uint8_t *data, int len) {
    (void)t;
    bus_ctx *bus = ctx;
    struct can_frame frame;
    memset(&frame, 0, sizeof frame);
    frame.can_id = id;
    frame.can_dlc = (uint8_t)len;
    memcpy(frame.data, data, (size_t)len);
    if (write(bus->fd, &frame, sizeof frame) != (ssize_t)sizeof frame) {
        bus->failed_sends++; /* counted, as BusPort counts a send that did not go */
    }
}

static void log_fire(void *ctx, double t, int k, const char *gid, const plc_bits *marking) {
    (void)ctx;
    (void)marking;
    printf("fire %.9f %s %s\n", t, plc_the_plan.transitions[k].name, gid ? gid : "-");
}

static void log_gate(void *ctx, double t, int signal, int value) {
    (void)ctx;
    printf("gate %.9f %s %d\n", t, plc_the_plan.signal_names[signal], value);
}

static void log_reject(void *ctx, double t, const char *reason, uint32_t id, const uint8_t *data, int len) {
    (void)ctx;
    (void)data;
    (void)len;
    printf("reject %.9f %s %03X\n", t, reason, (unsigned)id);
}

static void log_fail(void *ctx, const char *text) {
    (void)ctx;
    fprintf(stderr, "%s: %s\n", plc_the_plan.name, text);
}

static double seconds(const struct timespec *ts) { return (double)ts->tv_sec + (double)ts->tv_nsec * 1e-9; }

static struct timespec at_seconds(double s) {
    struct timespec ts;
    ts.tv_sec = (time_t)s;
    ts.tv_nsec = (long)((s - (double)ts.tv_sec) * 1e9);
    if (ts.tv_nsec >= 1000000000L) {
        ts.tv_sec++;
        ts.tv_nsec -= 1000000000L;
    }
    return ts;
}

int plc_socketcan(plc_node *node, const char *channel) {
    const plc_plan *p = &plc_the_plan;
    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) {
        fprintf(stderr, "%s: cannot open a CAN socket: %s\n", p->name, strerror(errno));
        return 2;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", channel);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        fprintf(stderr, "%s: no CAN interface %s: %s\n", p->name, channel, strerror(errno));
        close(fd);
        return 2;
    }
    struct can_filter filters[PLC_NREADS_MAX];
    for (int i = 0; i < p->nreads; i++) {
        filters[i].can_id = p->reads[i];
        filters[i].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
    }
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters, (socklen_t)(sizeof filters[0] * (size_t)p->nreads)) < 0) {
        fprintf(stderr, "%s: cannot set the acceptance filter: %s\n", p->name, strerror(errno));
        close(fd);
        return 2;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        fprintf(stderr, "%s: cannot bind to %s: %s\n", p->name, channel, strerror(errno));
        close(fd);
        return 2;
    }
    fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
    struct sigaction action;
    memset(&action, 0, sizeof action);
    action.sa_handler = on_term;
    sigaction(SIGTERM, &action, NULL);
    sigaction(SIGINT, &action, NULL);

    bus_ctx bus = {fd, 0};
    plc_out out = {bus_frame, log_fire, log_gate, log_reject, log_fail, &bus};
    plc_init(node, p, out);
    struct timespec now_ts;
    clock_gettime(CLOCK_MONOTONIC, &now_ts);
    double origin = seconds(&now_ts);
    plc_start(node, 0.0);
    uint64_t k = 0, beats = 0, overruns = 0;
    int overran = 0;
    while (!stopping) {
        double deadline = (double)k * p->cycle_s;
        struct timespec wake = at_seconds(origin + deadline);
        int rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &wake, NULL);
        if (rc == EINTR) {
            continue;
        }
        clock_gettime(CLOCK_MONOTONIC, &now_ts);
        double started = seconds(&now_ts) - origin;
        double late = started - deadline;
        if (late < 0.0) {
            late = 0.0;
        }
        struct can_frame frame;
        while (read(fd, &frame, sizeof frame) == (ssize_t)sizeof frame) {
            if (!(frame.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG))) {
                plc_deliver(node, frame.can_id & CAN_SFF_MASK, frame.data, frame.can_dlc);
            }
        }
        uint64_t next = (uint64_t)((started) / p->cycle_s) + 1; /* deadlines already missed are skipped */
        uint64_t skipped = next > k + 1 ? next - k - 1 : 0;
        /* on the real clock a controller's time is the clock's (as the Python scheduler's now) */
        plc_advance(node, started);
        plc_scan(node, started, 0, late, skipped, overran);
        if ((double)beats * p->heartbeat_s <= started) {
            plc_heartbeat(node, started);
            while ((double)beats * p->heartbeat_s <= started) {
                beats++; /* a heartbeat period missed is not made up for */
            }
        }
        fflush(stdout);
        clock_gettime(CLOCK_MONOTONIC, &now_ts);
        double execution = seconds(&now_ts) - origin - started;
        overran = execution > p->cycle_s;
        overruns += (uint64_t)overran;
        k = next > k + 1 ? next : k + 1;
    }
    fprintf(stderr, "%s: stopped after %llu scans, %llu overruns, %lu sends failed\n", p->name,
            (unsigned long long)node->scans, (unsigned long long)overruns, bus.failed_sends);
    close(fd);
    return 0;
}
