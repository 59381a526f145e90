/* `PROGRAM --channel vcan0 [--transcript FILE]`: the controller on a SocketCAN bus. Scans at
 * start + k*cycle on clock_nanosleep(TIMER_ABSTIME), a kernel acceptance filter (CAN_RAW_FILTER)
 * for exactly the frames the node reads, heartbeats at their period, overruns counted, the
 * operator's reset on SIGUSR1, a clean exit on SIGTERM; with a transcript, every step on record. */
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>
#include <unistd.h>

#include "lockstep.h"

static volatile sig_atomic_t stopping = 0;
static volatile sig_atomic_t reset_pending = 0;

static void on_term(int signum) {
    (void)signum;
    stopping = 1;
}

static void on_reset(int signum) {
    (void)signum;
    reset_pending = 1;
}

typedef struct {
    int fd;
    unsigned long failed_sends;
    plc_lines *transcript; /* NULL: none */
} bus_ctx;

static void bus_frame(void *ctx, double t, uint32_t id, const uint8_t *data, int len) {
    bus_ctx *bus = ctx;
    struct can_frame frame;
    memset(&frame, 0, sizeof frame);
    frame.can_id = id;
    frame.can_dlc = (uint8_t)len;
    memcpy(frame.data, data, (size_t)len);
    if (write(bus->fd, &frame, sizeof frame) != (ssize_t)sizeof frame) {
        bus->failed_sends++; /* counted, as BusPort counts a send that did not go */
    }
    if (bus->transcript) {
        plc_line_frame(bus->transcript, t, id, data, len);
    }
}

static void log_fire(void *ctx, double t, int k, const char *gid, const plc_bits *marking) {
    bus_ctx *bus = ctx;
    printf("fire %.9f %s %s\n", t, plc_the_plan.transitions[k].name, gid ? gid : "-");
    if (bus->transcript) {
        plc_line_fire(bus->transcript, t, k, gid, marking);
    }
}

static void log_gate(void *ctx, double t, int signal, int value) {
    bus_ctx *bus = ctx;
    printf("gate %.9f %s %d\n", t, plc_the_plan.signal_names[signal], value);
    if (bus->transcript) {
        plc_line_gate(bus->transcript, t, signal, value);
    }
}

static void log_reject(void *ctx, double t, const char *reason, uint32_t id, const uint8_t *data, int len) {
    bus_ctx *bus = ctx;
    printf("reject %.9f %s %03X\n", t, reason, (unsigned)id);
    if (bus->transcript) {
        plc_line_reject(bus->transcript, t, reason, id, data, len);
    }
}

static void log_fail(void *ctx, const char *text) {
    (void)ctx;
    fprintf(stderr, "%s: %s\n", plc_the_plan.name, text);
}

/* Times are whole nanoseconds since the start, so a time written with nine decimals and read back
 * is the very double the controller used (a transcript re-executed decides as the run did). */
#define NS 1000000000LL

static int64_t ns_of(const struct timespec *ts) { return (int64_t)ts->tv_sec * NS + ts->tv_nsec; }

static double secs(int64_t ns) { return (double)ns / 1e9; }

static int64_t clock_ns(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return ns_of(&ts);
}

static struct timespec at_ns(int64_t ns) {
    struct timespec ts;
    ts.tv_sec = (time_t)(ns / NS);
    ts.tv_nsec = (long)(ns % NS);
    return ts;
}

static void print_clock(FILE *f, const char *name, int64_t ns) {
    fprintf(f, " %s=%lld.%09lld", name, (long long)(ns / NS), (long long)(ns % NS));
}

/* The transcript (`--transcript FILE`): the lockstep stream of the run, every input line the
 * controller was given after "< " and every output it made after "> ", times in seconds since its
 * start; the first line says on which clock that start was (CLOCK_MONOTONIC, with CLOCK_REALTIME
 * read at the same instant). */
static FILE *open_transcript(const char *path, plc_lines *lines) {
    static char buffer[1 << 16];
    FILE *f = fopen(path, "w");
    if (f == NULL) {
        return NULL;
    }
    setvbuf(f, buffer, _IOFBF, sizeof buffer);
    lines->f = f;
    lines->prefix = "> ";
    return f;
}

static void transcript_header(FILE *f, int64_t origin_ns) {
    fprintf(f, "plcnet-transcript 1 %s", plc_the_plan.name);
    print_clock(f, "monotonic", origin_ns);
    print_clock(f, "realtime", clock_ns(CLOCK_REALTIME) - (clock_ns(CLOCK_MONOTONIC) - origin_ns));
    fprintf(f, "\n");
}

static int open_socket(const plc_plan *p, const char *channel) {
    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (fd < 0) {
        fprintf(stderr, "%s: cannot open a CAN socket: %s\n", p->name, strerror(errno));
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", channel);
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0) {
        fprintf(stderr, "%s: no CAN interface %s: %s\n", p->name, channel, strerror(errno));
        close(fd);
        return -1;
    }
    struct can_filter filters[PLC_NREADS_MAX];
    for (int i = 0; i < p->nreads; i++) {
        filters[i].can_id = p->reads[i];
        filters[i].can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG;
    }
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, filters, (socklen_t)(sizeof filters[0] * (size_t)p->nreads)) < 0) {
        fprintf(stderr, "%s: cannot set the acceptance filter: %s\n", p->name, strerror(errno));
        close(fd);
        return -1;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        fprintf(stderr, "%s: cannot bind to %s: %s\n", p->name, channel, strerror(errno));
        close(fd);
        return -1;
    }
    /* a receive queue deep enough for a scan or two the scheduler withheld, and the kernel's count
     * of what it dropped all the same (SO_RXQ_OVFL: with every frame received) */
    int queue = 1 << 20, one = 1;
    setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &queue, sizeof queue);
    setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one);
    fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
    return fd;
}

/* One frame from the socket (1), or none waiting (0); `dropped`: the kernel's count so far of
 * frames it dropped for this socket, its receive queue full. */
static int receive(int fd, struct can_frame *frame, uint32_t *dropped) {
    char control[CMSG_SPACE(sizeof(uint32_t))];
    struct iovec iov = {frame, sizeof *frame};
    struct msghdr msg;
    memset(&msg, 0, sizeof msg);
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control;
    msg.msg_controllen = sizeof control;
    if (recvmsg(fd, &msg, 0) != (ssize_t)sizeof *frame) {
        return 0;
    }
    for (struct cmsghdr *c = CMSG_FIRSTHDR(&msg); c != NULL; c = CMSG_NXTHDR(&msg, c)) {
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
            memcpy(dropped, CMSG_DATA(c), sizeof *dropped);
        }
    }
    return 1;
}

int plc_socketcan(plc_node *node, const char *channel, const char *transcript) {
    const plc_plan *p = &plc_the_plan;
    int fd = open_socket(p, channel);
    if (fd < 0) {
        return 2;
    }
    struct sigaction action;
    memset(&action, 0, sizeof action);
    action.sa_handler = on_term;
    sigaction(SIGTERM, &action, NULL);
    sigaction(SIGINT, &action, NULL);
    action.sa_handler = on_reset; /* the operator's reset, as the Python daemon takes it */
    sigaction(SIGUSR1, &action, NULL);

    static plc_lines lines;
    bus_ctx bus = {fd, 0, NULL};
    FILE *log = NULL;
    if (transcript != NULL) {
        log = open_transcript(transcript, &lines);
        if (log == NULL) {
            fprintf(stderr, "%s: cannot write the transcript %s: %s\n", p->name, transcript, strerror(errno));
            close(fd);
            return 2;
        }
        bus.transcript = &lines;
    }
    plc_out out = {bus_frame, log_fire, log_gate, log_reject, log_fail, &bus};
    plc_init(node, p, out);
    /* the clock starts once the node's memory is touched: a first scan not late by its page faults */
    int64_t origin = clock_ns(CLOCK_MONOTONIC);
    if (log) {
        transcript_header(log, origin);
        fprintf(log, "< start %.9f\n", 0.0);
    }
    plc_start(node, 0.0);
    const int64_t cycle = llround(p->cycle_s * 1e9), beat = llround(p->heartbeat_s * 1e9);
    int64_t k = 0, beats = 0;
    uint64_t overruns = 0;
    uint32_t dropped = 0, noted = 0; /* frames the kernel dropped, and how many are on record */
    int overran = 0;
    while (!stopping && !node->failed) {
        int64_t deadline = k * cycle;
        struct timespec wake = at_ns(origin + deadline);
        int rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &wake, NULL);
        if (rc == EINTR) {
            continue;
        }
        int64_t started = clock_ns(CLOCK_MONOTONIC) - origin;
        double at = secs(started);
        int64_t late = started > deadline ? started - deadline : 0;
        int reset = reset_pending;
        reset_pending = 0;
        int busy = 0;
        struct can_frame frame;
        while (receive(fd, &frame, &dropped)) {
            if (dropped != noted) {
                if (log) fprintf(log, "# dropped %lu\n", (unsigned long)(dropped - noted));
                noted = dropped;
            }
            if (!(frame.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG))) {
                uint32_t id = frame.can_id & CAN_SFF_MASK;
                if (log) {
                    char text[64];
                    plc_frame_text(text, sizeof text, id, frame.data, frame.can_dlc);
                    fprintf(log, "< (%.9f) can0 %s\n", at, text);
                }
                plc_deliver(node, id, frame.data, frame.can_dlc);
                busy = 1;
            }
        }
        int64_t next = started / cycle + 1; /* deadlines already missed are skipped */
        int64_t skipped = next > k + 1 ? next - k - 1 : 0;
        /* on the real clock a controller's time is the clock's (as the Python scheduler's now) */
        if (log) fprintf(log, "< advance %.9f\n", at);
        plc_advance(node, at);
        if (log) {
            fprintf(log, "< scan %.9f", at);
            if (reset) fprintf(log, " reset");
            if (late) fprintf(log, " late=%.9f", secs(late));
            if (skipped) fprintf(log, " skipped=%lld", (long long)skipped);
            if (overran) fprintf(log, " overrun");
            fprintf(log, "\n");
        }
        uint64_t firings = node->firings;
        plc_scan(node, at, reset, secs(late), (uint64_t)skipped, overran);
        busy |= node->firings != firings;
        if (beats * beat <= started) {
            if (log) fprintf(log, "< heartbeat %.9f\n", at);
            plc_heartbeat(node, at);
            busy = 1;
            while (beats * beat <= started) {
                beats++; /* a heartbeat period missed is not made up for */
            }
        }
        fflush(stdout);
        if (log && (busy || reset)) {
            fflush(log); /* what a scan read or did is on file before the next one (a kill loses less) */
        }
        int64_t execution = clock_ns(CLOCK_MONOTONIC) - origin - started;
        overran = execution > cycle;
        overruns += (uint64_t)overran;
        k = next > k + 1 ? next : k + 1;
    }
    int64_t ended = clock_ns(CLOCK_MONOTONIC) - origin;
    fprintf(stderr, "%s: stopped after %llu scans, %llu overruns, %lu sends failed, %lu frames dropped\n",
            p->name, (unsigned long long)node->scans, (unsigned long long)overruns, bus.failed_sends,
            (unsigned long)dropped);
    if (log) {
        fprintf(log, "# stopped %.9f: %llu scans, %llu overruns, %lu sends failed, %lu frames dropped\n",
                secs(ended), (unsigned long long)node->scans, (unsigned long long)overruns, bus.failed_sends,
                (unsigned long)dropped);
        fclose(log);
    }
    close(fd);
    return node->failed ? 2 : 0;
}
