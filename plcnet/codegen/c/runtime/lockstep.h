#ifndef PLC_LOCKSTEP_H
#define PLC_LOCKSTEP_H

#include <stdio.h>

#include "node.h"

/* Where the protocol's output lines go (frames sent, firings, gate changes, rejections): a stream,
 * each line after a prefix ("" on the lockstep pipe, "> " in a SocketCAN transcript). */
typedef struct {
    FILE *f;
    const char *prefix;
} plc_lines;

int plc_frame_text(char *out, size_t size, uint32_t id, const uint8_t *data, int len);
void plc_line_frame(void *ctx, double t, uint32_t id, const uint8_t *data, int len);
void plc_line_fire(void *ctx, double t, int k, const char *gid, const plc_bits *marking);
void plc_line_gate(void *ctx, double t, int signal, int value);
void plc_line_reject(void *ctx, double t, const char *reason, uint32_t id, const uint8_t *data, int len);

int plc_lockstep(plc_node *node, FILE *in, FILE *times);
int plc_socketcan(plc_node *node, const char *channel, const char *transcript);

#endif
