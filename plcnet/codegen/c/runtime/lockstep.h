#ifndef PLC_LOCKSTEP_H
#define PLC_LOCKSTEP_H

#include <stdio.h>

#include "node.h"

int plc_lockstep(plc_node *node, FILE *in);
int plc_socketcan(plc_node *node, const char *channel);

#endif
