/* `PROGRAM --lockstep`: the controller driven scan by scan over stdin/stdout (lockstep protocol 1).
 * After each input line, what the controller did in response, then a line holding only ".". */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "lockstep.h"

int plc_frame_text(char *out, size_t size, uint32_t id, const uint8_t *data, int len) {
    int n = snprintf(out, size, "%03X#", (unsigned)id);
    for (int i = 0; i < len && n + 3 < (int)size; i++) {
        n += snprintf(out + n, size - (size_t)n, "%02X", data[i]);
    }
    return n;
}

void plc_line_frame(void *ctx, double t, uint32_t id, const uint8_t *data, int len) {
    const plc_lines *lines = ctx;
    char text[64];
    plc_frame_text(text, sizeof text, id, data, len);
    fprintf(lines->f, "%s(%.9f) can0 %s\n", lines->prefix, t, text);
}

void plc_line_fire(void *ctx, double t, int k, const char *gid, const plc_bits *marking) {
    const plc_lines *lines = ctx;
    const plc_plan *p = &plc_the_plan;
    fprintf(lines->f, "%sfire %.9f %s %s ", lines->prefix, t, p->transitions[k].name, gid ? gid : "-");
    int any = 0;
    for (int i = 0; i < p->nplaces; i++) {
        if (marking->w[i / 64] >> (i % 64) & 1u) {
            fprintf(lines->f, "%s%s", any ? "," : "", p->place_names[i]);
            any = 1;
        }
    }
    fprintf(lines->f, "%s\n", any ? "" : "-");
}

void plc_line_gate(void *ctx, double t, int signal, int value) {
    const plc_lines *lines = ctx;
    fprintf(lines->f, "%sgate %.9f %s %d\n", lines->prefix, t, plc_the_plan.signal_names[signal], value);
}

void plc_line_reject(void *ctx, double t, const char *reason, uint32_t id, const uint8_t *data, int len) {
    const plc_lines *lines = ctx;
    char text[64];
    plc_frame_text(text, sizeof text, id, data, len);
    fprintf(lines->f, "%sreject %.9f %s %s\n", lines->prefix, t, reason, text);
}

static void on_fail(void *ctx, const char *text) {
    (void)ctx;
    printf("error %s\n", text);
}

static int parse_time(const char *text, double *t) {
    char *end;
    *t = strtod(text, &end);
    return end != text && (*end == '\0' || *end == ' ' || *end == ')');
}

static int hexval(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

/* "(T) can0 ID#DATA" */
static int parse_frame(plc_node *node, char *line) {
    double t;
    if (!parse_time(line + 1, &t)) return 0;
    char *space = strchr(line, ' ');
    if (space == NULL) return 0;
    char *frame = strchr(space + 1, ' ');
    if (frame == NULL) return 0;
    frame++;
    char *hash = strchr(frame, '#');
    if (hash == NULL || hash - frame != 3) return 0;
    uint32_t id = 0;
    for (int i = 0; i < 3; i++) {
        int v = hexval(frame[i]);
        if (v < 0) return 0;
        id = id * 16 + (uint32_t)v;
    }
    uint8_t data[8];
    int len = 0;
    const char *d = hash + 1;
    while (d[0] && d[1]) {
        int hi = hexval(d[0]), lo = hexval(d[1]);
        if (hi < 0 || lo < 0 || len >= 8) return 0;
        data[len++] = (uint8_t)(hi * 16 + lo);
        d += 2;
    }
    if (*d) return 0;
    plc_deliver(node, id, data, len);
    return 1;
}

/* A scan's or a heartbeat's time at the very float the run's scheduler had for the deadline it
 * stands for (origin + k*period), where nine decimals moved it off that float (the reference
 * program's `on_grid`); any other time as it is. */
#define GRID_SNAP_S 2e-9

static double on_grid(double t, double origin, double period) {
    double grid = origin + nearbyint((t - origin) / period) * period;
    return fabs(grid - t) <= GRID_SNAP_S ? grid : t;
}

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* `times`: where each scan's duration goes, in nanoseconds, one a line (NULL: nowhere) */
static int parse_scan(plc_node *node, char *rest, double origin, FILE *times) {
    double t, late = 0.0;
    unsigned long long skipped = 0;
    int reset = 0, overrun = 0;
    char *word = strtok(rest, " ");
    if (word == NULL || !parse_time(word, &t)) return 0;
    while ((word = strtok(NULL, " ")) != NULL) {
        if (strcmp(word, "reset") == 0) {
            reset = 1;
        } else if (strcmp(word, "overrun") == 0) {
            overrun = 1;
        } else if (strncmp(word, "late=", 5) == 0) {
            if (!parse_time(word + 5, &late)) return 0;
        } else if (strncmp(word, "skipped=", 8) == 0) {
            char *end;
            skipped = strtoull(word + 8, &end, 10);
            if (*end) return 0;
        } else {
            return 0;
        }
    }
    int64_t begun = times ? now_ns() : 0;
    plc_scan(node, on_grid(t, origin, node->plan->cycle_s), reset, late, skipped, overrun);
    if (times) {
        fprintf(times, "%lld\n", (long long)(now_ns() - begun));
    }
    return 1;
}

int plc_lockstep(plc_node *node, FILE *in, FILE *times) {
    static plc_lines lines;
    lines.f = stdout;
    lines.prefix = "";
    plc_out out = {plc_line_frame, plc_line_fire, plc_line_gate, plc_line_reject, on_fail, &lines};
    plc_init(node, &plc_the_plan, out);
    printf("plcnet-lockstep 1 %s\n", plc_the_plan.name);
    fflush(stdout);
    static char line[4096];
    int started = 0;
    double origin = 0.0;
    while (fgets(line, sizeof line, in) != NULL) {
        size_t n = strlen(line);
        while (n && (line[n - 1] == '\n' || line[n - 1] == '\r')) line[--n] = '\0';
        int ok = 1;
        double t;
        if (strcmp(line, "quit") == 0) {
            return 0;
        }
        if ((strncmp(line, "start ", 6) == 0) == started) {
            printf("error %s: %s\n", started ? "a second start" : "an event before start", line);
            fflush(stdout);
            return 2;
        }
        started = 1;
        if (line[0] == '(') {
            ok = parse_frame(node, line);
        } else if (strncmp(line, "scan ", 5) == 0) {
            ok = parse_scan(node, line + 5, origin, times);
        } else if (strncmp(line, "start ", 6) == 0 && (ok = parse_time(line + 6, &t))) {
            origin = t;
            plc_start(node, t);
        } else if (strncmp(line, "heartbeat ", 10) == 0 && (ok = parse_time(line + 10, &t))) {
            plc_heartbeat(node, on_grid(t, origin, node->plan->heartbeat_s));
        } else if (strncmp(line, "advance ", 8) == 0 && (ok = parse_time(line + 8, &t))) {
            plc_advance(node, t);
        } else if (strncmp(line, "crash ", 6) == 0 && (ok = parse_time(line + 6, &t))) {
            plc_crash(node, t);
        } else if (strncmp(line, "resume ", 7) == 0 && (ok = parse_time(line + 7, &t))) {
            plc_resume(node, t);
        } else if (strncmp(line, "drop ", 5) == 0 && (ok = parse_time(line + 5, &t))) {
            plc_drop(node, t);
        } else {
            ok = 0;
        }
        if (!ok) {
            printf("error cannot read input line: %s\n", line);
            fflush(stdout);
            return 2;
        }
        if (node->failed) {
            fflush(stdout);
            return 2;
        }
        printf(".\n");
        fflush(stdout);
    }
    return 0;
}
