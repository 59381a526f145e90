/* The fixed runtime of a generated plcnet controller: the tables a controller is made of (written
 * by `plcnet codegen` into plan.c beside plan_limits.h) and the functions that play them.
 *
 * Every number a decision depends on comes from the tables, computed by the same Python code that
 * builds the Python controller, so the two make the same decisions on the same inputs. Times are
 * doubles (IEEE, as Python's floats), compared and added in the order the Python code does it.
 * Nothing is allocated: every table is static, every buffer fixed by plan_limits.h. */
#ifndef PLC_H
#define PLC_H

#include <stddef.h>
#include <stdint.h>

#include "plan_limits.h"

/* ---- the cell's messages (generated from its DBC; packed by the cantools codec) ---------------- */

typedef struct {
    int64_t value;
    const char *name;
} plc_choice_entry;

typedef struct {
    const char *name;
    int nchoices;
    const plc_choice_entry *choices;
} plc_signal;

typedef struct {
    const char *name;
    uint32_t id;
    uint8_t length;
    uint8_t crc_byte;
    uint8_t crc_start; /* the CRC state after the data id */
    int nsignals;
    const plc_signal *signals;
    int counter; /* index of the Counter signal */
    int crc;     /* index of the CRC signal */
} plc_message;

extern const plc_message plc_messages[PLC_NMESSAGES];

/* Pack raw signal values (message signal order) into data; unpack back. The cantools codec. */
int plc_pack(int message, const int64_t *raw, uint8_t *data);
int plc_unpack(int message, const uint8_t *data, int64_t *raw);

/* ---- the controller's net ------------------------------------------------------------------- */

typedef struct {
    uint64_t w[PLC_NW];
} plc_bits;

typedef struct {
    int16_t signal;
    uint8_t internal;
    uint8_t stopping; /* the signal value that stops it: 0 for a permissive gate, 1 for an inhibitive one */
} plc_gate;

typedef struct {
    const char *name;
    plc_bits pre, out_only, touch, flip;
    int ngates;
    const plc_gate *gates;
    int ncommands;
    const int64_t *const *commands; /* raw Command signals of this machine's output arcs */
} plc_transition;

typedef struct {
    int nterms;
    const int16_t *places;
    const int32_t *weights;
    int64_t value;
} plc_invariant;

typedef struct {
    int sig;
    int64_t raw0, raw1; /* the raw values that read 0 and 1 (-1: none) */
    int name, complement;
} plc_flag;

typedef struct {
    int64_t raw;
    int name;
} plc_at;

typedef struct {
    int machine_message;   /* its Status */
    int state_sig, seq_sig, error_sig, position_sig, moving_sig;
    int64_t state_raw[5];  /* idle, busy, done, error, fault (-1: no such choice) */
    int state_name[5];
    int nflags;
    const plc_flag *flags;
    int nat;
    const plc_at *at;
    int nextra;
    const plc_at *extra;
} plc_status;

typedef struct {
    const char *gid;
    int number;
    int coordinated;  /* via the coordinator (else direct) */
    int part;         /* this controller's transition, -1: none */
    int role;         /* 0 participant, 1 initiator, 2 responder, -1 not ours */
    int peer_node;    /* direct: the peer's node id */
    uint64_t conflicts;  /* globals whose parts here share an input place */
    /* system controller's view */
    uint64_t machines;   /* bit per machine index (plc_plan.machines) */
    int system_part;     /* the system's part, -1: none */
    uint64_t coord_conflict; /* coordinated globals it conflicts with (CoordinatorSide.conflict) */
    uint64_t drop[PLC_NMACHINES_MAX]; /* per machine: reports dropped when it fires */
} plc_global;

typedef struct {
    const char *name;        /* the controller's name (R, CV1, system) */
    int is_system;
    int nplaces, ntrans, nsignals, nglobals;
    int node_id;
    double cycle_s, heartbeat_s, watchdog_s, retry_s, command_timeout_s, device_silence_s;
    const char *const *place_names;
    plc_bits initial;
    const plc_transition *transitions; /* arbitration order */
    int nrotations;
    const int *rotation_base;
    const int *rotation_size;
    int ninvariants;
    const plc_invariant *invariants;
    const char *const *signal_names;
    int nstatus;
    const plc_status *status;  /* the machines whose Status it reads, cell order */
    int own_status;            /* index in status of its own machine, -1: none */
    int done_signal;           /* <M>.done */
    const plc_global *globals; /* the plan's globals, plan order */
    const int *globals_by_gid; /* plan indices sorted by gid text */
    int nreads;
    const uint32_t *reads;     /* acceptance filter */
    /* messages it sends (-1: none) */
    int msg_heartbeat, msg_fault, msg_command, msg_report, msg_sync, msg_fire, msg_resync;
    int command_seq_sig, command_code_sig;
    const int64_t *reset_command; /* raw Command signals of the reset */
    /* messages it reads */
    int msg_fire_in, msg_release_in, msg_resync_in;
    int nmachines;                         /* system: machine controllers; machine: peers */
    const char *const *machines;
    const int *machine_node;
    const int *machine_heartbeat;          /* system: their heartbeat, report and fault messages */
    const int *machine_report;
    const int *machine_fault;
    const int *peer_sync;                  /* machine: each peer's Sync message */
} plc_plan;

extern const plc_plan plc_the_plan;

/* choices by name: the raw value, or -1 */
int plc_signal_index(int message, const char *name);

#endif
