/* One controller as a PLC node: its engine, its endpoint, its protocol memory, and what it sends.
 * The same state and the same steps as plcnet.control (node.py, machine.py, system.py,
 * protocol.py, plcnet.net.engine, plcnet.fieldbus.endpoint), driven from outside: a lockstep
 * harness or the SocketCAN loop calls plc_scan, plc_heartbeat, plc_advance at the times it chooses. */
#ifndef PLC_NODE_H
#define PLC_NODE_H

#include "plc.h"

#define PLC_QUEUE 4096       /* frames delivered and not yet scanned */
#define PLC_FIRE_LOG 64      /* Fires remembered per node (system.py FIRE_LOG) */
#define PLC_REFIRED 512      /* (global, seq) pairs sent again, per node */

enum { ST_INIT, ST_RUN, ST_HOLD, ST_FAULT, ST_STOP };

typedef struct {
    void (*frame)(void *ctx, double t, uint32_t id, const uint8_t *data, int len);
    void (*fire)(void *ctx, double t, int transition, const char *gid, const plc_bits *marking);
    void (*gate)(void *ctx, double t, int signal, int value);
    void (*reject)(void *ctx, double t, const char *reason, uint32_t id, const uint8_t *data, int len);
    void (*fail)(void *ctx, const char *text); /* the program cannot go on */
    void *ctx;
} plc_out;

typedef struct {
    uint32_t id;
    uint8_t len;
    uint8_t data[8];
} plc_raw_frame;

typedef struct {
    int message;
    int64_t raw[PLC_MAXSIG];
} plc_frame;

typedef struct {
    int g;
    int seq;
    int count;
} plc_refire;

typedef struct {
    const plc_plan *plan;
    plc_out out;
    int state;
    int suspended;
    int reset_requested;
    double now;          /* the time of what runs */
    double started_at;
    int failed;          /* a condition the program cannot go on from */
    int aborted;         /* the scan that runs failed (an internal fault): it ends here */
    int faults;
    uint64_t firings;
    /* statistics */
    uint64_t scans;
    uint64_t overruns;
    uint64_t skipped;
    double lateness_max_s;
    /* engine */
    plc_bits marking;
    uint8_t sig[PLC_NSIGNALS_MAX];
    int rank[PLC_NTRANS_MAX];
    int by_rank[PLC_NTRANS_MAX];
    int last_winner[PLC_NROT_MAX];
    int block_of[PLC_NTRANS_MAX];   /* rotation of each transition, -1: none */
    /* endpoint */
    uint8_t tx_counter[PLC_NMESSAGES];
    int16_t rx_counter[PLC_NMESSAGES]; /* -1: none yet */
    int by_id[2048];                   /* frame id -> message, -1 */
    uint8_t reads[2048];
    plc_raw_frame queue[PLC_QUEUE];
    int qhead, qlen;
    plc_frame image[PLC_QUEUE];      /* the input image of the scan that runs */
    /* machine controller */
    int8_t ctl_sig[PLC_NSIGNALS_MAX];   /* the controller's last signal values, -1: never set */
    int have_status[PLC_NSTATUS_MAX];
    int64_t status_raw[PLC_NSTATUS_MAX][PLC_MAXSIG];
    int status_nsig[PLC_NSTATUS_MAX];
    int status_name[PLC_NSTATUS_MAX][PLC_STATUS_SIGNALS_MAX];
    uint8_t status_val[PLC_NSTATUS_MAX][PLC_STATUS_SIGNALS_MAX];
    int status_order[PLC_NSTATUS_MAX];
    int nstatus_order;
    int command_seq, completed_seq;
    int has_command_sent;
    double command_sent_at, command_resent_at;
    int has_command_frame;
    int64_t command_frame[PLC_MAXSIG];
    const int64_t *last_command;
    int has_last_status;
    double last_status_at;
    uint64_t reports_sent, fires_done;
    int resync;
    int fired_seq[PLC_NGLOBALS_MAX];
    int pending_seq[PLC_NGLOBALS_MAX];  /* 0: none */
    double pending_since[PLC_NGLOBALS_MAX];
    uint64_t pending_order[PLC_NGLOBALS_MAX];
    uint64_t pending_counter;
    int requests[PLC_NGLOBALS_MAX];     /* 0: none */
    const int64_t *again;               /* the command a reset interrupted: given again once reset */
    /* system controller */
    int has_seen[PLC_NMACHINES_MAX];
    double last_seen[PLC_NMACHINES_MAX];
    int has_node_state[PLC_NMACHINES_MAX];
    int64_t node_state[PLC_NMACHINES_MAX];
    uint64_t faulted, down, waiting, heard_from, lost_memory;
    int holding;
    uint64_t global_firings;
    int64_t reports_received[PLC_NMACHINES_MAX];
    int64_t fires_sent[PLC_NMACHINES_MAX];
    int64_t fires_at_beat[PLC_NMACHINES_MAX];
    int log_g[PLC_NMACHINES_MAX][PLC_FIRE_LOG];
    int log_seq[PLC_NMACHINES_MAX][PLC_FIRE_LOG];
    int log_start[PLC_NMACHINES_MAX], log_len[PLC_NMACHINES_MAX];
    plc_refire refired[PLC_NMACHINES_MAX][PLC_REFIRED];
    int nrefired[PLC_NMACHINES_MAX];
    int has_exhausted[PLC_NMACHINES_MAX];
    double exhausted_at[PLC_NMACHINES_MAX];
    int has_starts[PLC_NMACHINES_MAX];
    int64_t starts_seen[PLC_NMACHINES_MAX];
    /* a Resync not answered yet: the node's Reports count when asked, heartbeats since, asks left */
    int resync_on[PLC_NMACHINES_MAX];
    int64_t resync_reports[PLC_NMACHINES_MAX];
    int resync_beats[PLC_NMACHINES_MAX], resync_left[PLC_NMACHINES_MAX];
    int coord_fired[PLC_NGLOBALS_MAX];
    int reports[PLC_NGLOBALS_MAX][PLC_NMACHINES_MAX]; /* 0: none */
} plc_node;

/* life cycle (node.c) */
void plc_init(plc_node *node, const plc_plan *plan, plc_out out);
void plc_start(plc_node *node, double at);
void plc_deliver(plc_node *node, uint32_t id, const uint8_t *data, int len);
void plc_scan(plc_node *node, double at, int reset, double late, uint64_t skipped, int overrun);
void plc_heartbeat(plc_node *node, double at);
void plc_advance(plc_node *node, double until);
void plc_crash(plc_node *node, double at);
void plc_resume(plc_node *node, double at);
void plc_drop(plc_node *node, double at);
int plc_reads(const plc_node *node, uint32_t id);

/* shared by the controllers */
void plc_send(plc_node *node, int message, int64_t *raw);
void plc_fault(plc_node *node, const char *code);
void plc_run_heartbeat(plc_node *node);
void plc_fired(plc_node *node, int k, const char *gid, const plc_bits *marking);
int plc_fireable(const plc_node *node, int k);
void plc_engine_scan(plc_node *node, const uint8_t *skip, const plc_bits *used0, int *fired, plc_bits *markings,
                     int *nfired);
int plc_fire_promised(plc_node *node, int k);
int plc_choose(const plc_node *node, const int *candidates, int n);
void plc_set_signal(plc_node *node, int signal, int value);
int plc_global_by_number(const plc_plan *p, int64_t number); /* the global of a frame's number, -1: none */
int64_t plc_state_raw(const plc_node *node, int message, int state);
int plc_next_seq(int seq);
int64_t plc_choice(int message, int signal, const char *name);

/* the controllers */
void plc_machine_scan(plc_node *node, const plc_frame *frames, int n);
void plc_machine_resume(plc_node *node);
void plc_machine_heartbeat_counts(const plc_node *node, int64_t *reports, int64_t *fires, int *fresh);
void plc_system_scan(plc_node *node, const plc_frame *frames, int n);
void plc_system_after_fault(plc_node *node);
int plc_system_fresh(const plc_node *node);

#endif
