/* The system controller (plcnet/control/system.py): the conceptual net and the coordinator
 * (CoordinatorSide in plcnet/control/protocol.py), heartbeats, holds and resets, step for step. */
#include <string.h>

#include "node.h"

#define SILENT_HEARTBEATS 3
#define REFIRE_MARGIN 4
#define REFIRE_LIMIT 3
#define GIVE_UP_HEARTBEATS 10
#define RESYNC_WAIT_HEARTBEATS 2
#define RESYNC_LIMIT 3

static int64_t mod256(int64_t x) { return ((x % 256) + 256) % 256; }

static int machine_of(const plc_plan *p, int message, const int *table) {
    for (int i = 0; i < p->nmachines; i++) {
        if (table[i] == message) {
            return i;
        }
    }
    return -1;
}

int plc_system_fresh(const plc_node *node) {
    int any = 0;
    for (int g = 0; g < node->plan->nglobals; g++) {
        any |= node->coord_fired[g] != 0;
    }
    return !any && !node->heard_from;
}

static void hold(plc_node *node) {
    if (!node->holding) {
        node->holding = 1;
        if (node->state == ST_RUN) {
            node->state = ST_HOLD;
        }
        plc_run_heartbeat(node);
    }
}

void plc_system_after_fault(plc_node *node) { hold(node); }

static void faulted(plc_node *node, int m) {
    if (!(node->faulted >> m & 1u)) {
        node->faulted |= (uint64_t)1 << m;
        hold(node);
    }
}

static void send_fire(plc_node *node, int number, int64_t seq) {
    int m = node->plan->msg_fire;
    int64_t raw[PLC_MAXSIG] = {0};
    raw[plc_signal_index(m, "GlobalId")] = number;
    raw[plc_signal_index(m, "Sequence")] = seq;
    plc_send(node, m, raw);
}

static int refired_count(plc_node *node, int m, int g, int seq, int add) {
    for (int i = 0; i < node->nrefired[m]; i++) {
        plc_refire *r = &node->refired[m][i];
        if (r->g == g && r->seq == seq) {
            r->count += add;
            return r->count;
        }
    }
    if (!add) {
        return 0;
    }
    if (node->nrefired[m] >= PLC_REFIRED) {
        node->out.fail(node->out.ctx, "too many Fires sent again to one node");
        node->failed = 1;
        return 0;
    }
    node->refired[m][node->nrefired[m]++] = (plc_refire){g, seq, add};
    return add;
}

static void check_memory(plc_node *node, int m, const int64_t *raw, int msg) {
    int64_t starts = raw[plc_signal_index(msg, "Starts")];
    int fresh = raw[plc_signal_index(msg, "Fresh")] != 0;
    if (node->has_starts[m] && starts != node->starts_seen[m]) {
        node->fires_at_beat[m] = node->fires_sent[m];
        node->nrefired[m] = 0;
    }
    node->has_starts[m] = 1;
    node->starts_seen[m] = starts;
    if (node->lost_memory >> m & 1u) {
        return;
    }
    int any = 0;
    for (int g = 0; g < node->plan->nglobals; g++) {
        any |= node->coord_fired[g] != 0;
    }
    if (fresh && (node->heard_from >> m & 1u)) {
        /* restarted without its retained state */
    } else if (!fresh && raw[plc_signal_index(msg, "Fires")] && !any) {
        /* the system controller has no record of the Fires it acted on */
    } else {
        return;
    }
    node->lost_memory |= (uint64_t)1 << m;
    hold(node);
}

static void ask_reports(plc_node *node, int m, int64_t reports, int left) {
    const plc_plan *p = node->plan;
    int r = p->msg_resync;
    int64_t raw[PLC_MAXSIG] = {0};
    raw[plc_signal_index(r, "Node")] = p->machine_node[m];
    plc_send(node, r, raw);
    node->resync_on[m] = 1;
    node->resync_reports[m] = mod256(reports);
    node->resync_beats[m] = 0;
    node->resync_left[m] = left;
}

static void check_counts(plc_node *node, int m, int64_t reports, int64_t fires) {
    const plc_plan *p = node->plan;
    double now = node->now;
    if (mod256(node->reports_received[m] - reports)) {
        node->reports_received[m] = reports;
        ask_reports(node, m, reports, RESYNC_LIMIT);
    } else if (node->resync_on[m]) {
        if (reports != node->resync_reports[m]) { /* it sent its reports again */
            node->resync_on[m] = 0;
        } else if (node->resync_beats[m] + 1 < RESYNC_WAIT_HEARTBEATS) {
            node->resync_beats[m]++;
        } else if (node->resync_left[m]) { /* no answer: the ask (or the bus) may have lost it */
            ask_reports(node, m, reports, node->resync_left[m] - 1);
        } else {
            node->resync_on[m] = 0;
        }
    }
    int64_t due = node->fires_at_beat[m];
    node->fires_at_beat[m] = node->fires_sent[m];
    int64_t lost = mod256(due - fires);
    if (!lost) {
        node->nrefired[m] = 0;
        node->has_exhausted[m] = 0;
        return;
    }
    if (lost > mod256(node->fires_sent[m] - fires) || (node->lost_memory >> m & 1u)) {
        return;
    }
    int64_t len = node->log_len[m];
    int64_t end = len - (node->fires_sent[m] - due);
    int64_t start = end - lost - REFIRE_MARGIN;
    if (start < 0) {
        start = 0;
    }
    if (start > len) {
        start = len;
    }
    int64_t stop = end < 0 ? (end + len > 0 ? end + len : 0) : (end < len ? end : len);
    int again_g[PLC_FIRE_LOG], again_seq[PLC_FIRE_LOG];
    int nagain = 0;
    for (int64_t i = start; i < stop; i++) {
        int at = (int)((node->log_start[m] + i) % PLC_FIRE_LOG);
        int g = node->log_g[m][at], seq = node->log_seq[m][at];
        if (refired_count(node, m, g, seq, 0) < REFIRE_LIMIT) {
            again_g[nagain] = g;
            again_seq[nagain++] = seq;
        }
    }
    if (!nagain) {
        if (!node->has_exhausted[m]) {
            node->has_exhausted[m] = 1;
            node->exhausted_at[m] = now;
        }
        if (now - node->exhausted_at[m] >= GIVE_UP_HEARTBEATS * p->heartbeat_s && !(node->faulted >> m & 1u)) {
            node->faulted |= (uint64_t)1 << m;
            hold(node);
        }
        return;
    }
    for (int i = 0; i < nagain; i++) {
        refired_count(node, m, again_g[i], again_seq[i], 1);
        send_fire(node, p->globals[again_g[i]].number, again_seq[i]);
    }
}

static void read_frame(plc_node *node, const plc_frame *f) {
    const plc_plan *p = node->plan;
    int msg = f->message;
    int m;
    if ((m = machine_of(p, msg, p->machine_heartbeat)) >= 0) {
        int state_sig = plc_signal_index(msg, "State");
        int64_t state = f->raw[state_sig];
        node->has_seen[m] = 1;
        node->last_seen[m] = node->now;
        node->has_node_state[m] = 1;
        node->node_state[m] = state;
        if (state == plc_choice(msg, state_sig, "fault")) {
            faulted(node, m);
        }
        check_memory(node, m, f->raw, msg);
        check_counts(node, m, f->raw[plc_signal_index(msg, "Reports")], f->raw[plc_signal_index(msg, "Fires")]);
    } else if ((m = machine_of(p, msg, p->machine_fault)) >= 0) {
        faulted(node, m);
    } else if ((m = machine_of(p, msg, p->machine_report)) >= 0) {
        node->reports_received[m]++;
        node->heard_from |= (uint64_t)1 << m;
        int g = plc_global_by_number(p, f->raw[plc_signal_index(msg, "GlobalId")]);
        if (g < 0) {
            return;
        }
        const plc_global *spec = &p->globals[g];
        if (!spec->coordinated || !(spec->machines >> m & 1u)) {
            return; /* stale */
        }
        int64_t seq = f->raw[plc_signal_index(msg, "Sequence")];
        int state_sig = plc_signal_index(msg, "State");
        int enabled = f->raw[state_sig] == plc_choice(msg, state_sig, "enabled");
        int expected = plc_next_seq(node->coord_fired[g]);
        if (seq == expected) {
            node->reports[g][m] = enabled ? (int)seq : 0;
        } else if (seq == node->coord_fired[g] && enabled) {
            send_fire(node, spec->number, seq); /* it missed our Fire */
        }
    }
}

static void watch(plc_node *node) {
    const plc_plan *p = node->plan;
    double now = node->now;
    double limit = SILENT_HEARTBEATS * p->heartbeat_s;
    for (int m = 0; m < p->nmachines; m++) {
        uint64_t bit = (uint64_t)1 << m;
        if (!node->has_seen[m]) {
            if (!(node->waiting & bit) && now - node->started_at > limit) {
                node->waiting |= bit;
            }
            continue;
        }
        node->waiting &= ~bit;
        int silent = now - node->last_seen[m] > limit;
        if (silent && !(node->down & bit)) {
            node->down |= bit;
            hold(node);
        } else if (!silent && (node->down & bit)) {
            node->down &= ~bit;
        }
    }
}

static void reset(plc_node *node) {
    const plc_plan *p = node->plan;
    node->reset_requested = 0;
    int healthy = !node->down;
    for (int m = 0; m < p->nmachines; m++) {
        int heartbeat = p->machine_heartbeat[m];
        if (node->has_node_state[m] &&
            node->node_state[m] != plc_choice(heartbeat, plc_signal_index(heartbeat, "State"), "run")) {
            healthy = 0;
        }
    }
    if (node->lost_memory || !healthy) {
        return;
    }
    node->faulted = 0;
    memset(node->nrefired, 0, sizeof node->nrefired);
    memset(node->has_exhausted, 0, sizeof node->has_exhausted);
    node->holding = 0;
    if (node->state == ST_HOLD || node->state == ST_FAULT) {
        node->state = ST_RUN;
    }
}

static void fire(plc_node *node, int g) {
    const plc_plan *p = node->plan;
    const plc_global *spec = &p->globals[g];
    int seq = plc_next_seq(node->coord_fired[g]);
    node->coord_fired[g] = seq;
    for (int m = 0; m < p->nmachines; m++) {
        node->reports[g][m] = 0;
    }
    for (int m = 0; m < p->nmachines; m++) {
        for (int o = 0; o < p->nglobals; o++) {
            if (spec->drop[m] >> o & 1u) {
                node->reports[o][m] = 0;
            }
        }
    }
    send_fire(node, spec->number, seq);
    for (int m = 0; m < p->nmachines; m++) {
        if (spec->machines >> m & 1u) {
            node->fires_sent[m]++;
            int at;
            if (node->log_len[m] < PLC_FIRE_LOG) {
                at = (node->log_start[m] + node->log_len[m]++) % PLC_FIRE_LOG;
            } else {
                at = node->log_start[m];
                node->log_start[m] = (node->log_start[m] + 1) % PLC_FIRE_LOG;
            }
            node->log_g[m][at] = g;
            node->log_seq[m][at] = seq;
        }
    }
    node->global_firings++;
    if (spec->system_part >= 0) {
        if (!plc_fire_promised(node, spec->system_part)) {
            plc_fault(node, "internal");
            node->aborted = 1;
            return;
        }
        plc_bits marking = node->marking;
        plc_fired(node, spec->system_part, spec->gid, &marking);
    }
}

void plc_system_scan(plc_node *node, const plc_frame *frames, int n) {
    const plc_plan *p = node->plan;
    for (int i = 0; i < n; i++) {
        read_frame(node, &frames[i]);
    }
    watch(node);
    if (node->reset_requested) {
        reset(node);
    }
    if (node->state != ST_RUN) {
        return;
    }
    /* ready: every machine participant reported, the system part fireable, none down */
    uint64_t out = node->down | node->faulted;
    int with_part[PLC_NGLOBALS_MAX], without[PLC_NGLOBALS_MAX];
    int nwith = 0, nwithout = 0;
    for (int g = 0; g < p->nglobals; g++) {
        const plc_global *spec = &p->globals[g];
        if (!spec->coordinated || (out & spec->machines)) {
            continue;
        }
        if (spec->system_part >= 0 && !plc_fireable(node, spec->system_part)) {
            continue;
        }
        int all = 1;
        for (int m = 0; m < p->nmachines; m++) {
            if ((spec->machines >> m & 1u) && !node->reports[g][m]) {
                all = 0;
            }
        }
        if (!all) {
            continue;
        }
        if (spec->system_part >= 0) {
            with_part[nwith++] = g;
        } else {
            without[nwithout++] = g;
        }
    }
    /* arbitration: the system parts by the conceptual net's rules, then the others */
    int ordered[PLC_NGLOBALS_MAX];
    int nordered = 0;
    while (nwith) {
        int candidates[PLC_NGLOBALS_MAX];
        for (int i = 0; i < nwith; i++) {
            candidates[i] = p->globals[with_part[i]].system_part;
        }
        int best = plc_choose(node, candidates, nwith);
        int at = 0;
        while (candidates[at] != best) {
            at++;
        }
        ordered[nordered++] = with_part[at];
        for (int i = at; i + 1 < nwith; i++) {
            with_part[i] = with_part[i + 1];
        }
        nwith--;
    }
    for (int i = 0; i < nwithout; i++) {
        ordered[nordered++] = without[i];
    }
    int chosen[PLC_NGLOBALS_MAX];
    int nchosen = 0;
    for (int i = 0; i < nordered; i++) {
        int g = ordered[i], ok = 1;
        for (int j = 0; j < nchosen; j++) {
            if (p->globals[g].coord_conflict >> chosen[j] & 1u) {
                ok = 0;
            }
        }
        if (ok) {
            chosen[nchosen++] = g;
        }
    }
    for (int i = 0; i < nchosen; i++) {
        fire(node, chosen[i]);
        if (node->aborted) {
            return;
        }
    }
}
