/* A generated plcnet controller: `--lockstep` (stdin/stdout), else `--channel NAME` (SocketCAN),
 * `--transcript FILE` writing down every step it takes there; `--scan-times FILE` in lockstep: each
 * scan's duration (ns), for benchmarks. */
#include <stdio.h>
#include <string.h>

#include "lockstep.h"

static plc_node the_node; /* all the controller's memory: static, nothing allocated */

int main(int argc, char **argv) {
    const char *channel = "vcan0";
    const char *transcript = NULL;
    const char *scan_times = NULL;
    int lockstep = 0;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--lockstep") == 0) {
            lockstep = 1;
        } else if (strcmp(argv[i], "--channel") == 0 && i + 1 < argc) {
            channel = argv[++i];
        } else if (strcmp(argv[i], "--transcript") == 0 && i + 1 < argc) {
            transcript = argv[++i];
        } else if (strcmp(argv[i], "--scan-times") == 0 && i + 1 < argc) {
            scan_times = argv[++i];
        } else {
            fprintf(stderr, "usage: %s --lockstep [--scan-times FILE] | --channel NAME [--transcript FILE]\n", argv[0]);
            return 2;
        }
    }
    if (lockstep) {
        FILE *times = NULL;
        if (scan_times != NULL && (times = fopen(scan_times, "w")) == NULL) {
            fprintf(stderr, "%s: cannot write %s\n", argv[0], scan_times);
            return 2;
        }
        int code = plc_lockstep(&the_node, stdin, times);
        if (times != NULL) {
            fclose(times);
        }
        return code;
    }
    return plc_socketcan(&the_node, channel, transcript);
}
