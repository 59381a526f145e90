/* A machine controller (plcnet/control/machine.py) with its side of the protocols
 * (ParticipantSide in plcnet/control/protocol.py) and the gate signals of the Status frames it
 * reads (plcnet/fieldbus/signals.py), step for step in the same order. */
#include <string.h>

#include "node.h"

enum { IDLE, BUSY, DONE, ERROR, FAULT };
enum { ROLE_PARTICIPANT, ROLE_INITIATOR, ROLE_RESPONDER };

static int status_of_message(const plc_plan *p, int message) {
    for (int s = 0; s < p->nstatus; s++) {
        if (p->status[s].machine_message == message) {
            return s;
        }
    }
    return -1;
}

static int peer_of_message(const plc_plan *p, int message) {
    for (int i = 0; i < p->nmachines; i++) {
        if (p->peer_sync[i] == message) {
            return i;
        }
    }
    return -1;
}

/* status_signals(): the Status as gate signals, in the order Python's dict has them */
static void status_signals(plc_node *node, int s) {
    const plc_status *st = &node->plan->status[s];
    const int64_t *raw = node->status_raw[s];
    int n = 0;
    int64_t state = raw[st->state_sig];
    for (int i = 0; i < 5; i++) {
        node->status_name[s][n] = st->state_name[i];
        node->status_val[s][n++] = (uint8_t)(st->state_raw[i] >= 0 && state == st->state_raw[i]);
    }
    for (int f = 0; f < st->nflags; f++) {
        const plc_flag *flag = &st->flags[f];
        int64_t v = raw[flag->sig];
        int value;
        if (flag->raw0 >= 0 && v == flag->raw0) {
            value = 0;
        } else if (flag->raw1 >= 0 && v == flag->raw1) {
            value = 1;
        } else {
            continue;
        }
        node->status_name[s][n] = flag->name;
        node->status_val[s][n++] = (uint8_t)value;
        if (flag->complement >= 0) {
            node->status_name[s][n] = flag->complement;
            node->status_val[s][n++] = (uint8_t)!value;
        }
    }
    if (st->position_sig >= 0) {
        int64_t where = raw[st->position_sig];
        int still = st->moving_sig < 0 ? 1 : raw[st->moving_sig] == 0;
        for (int a = 0; a < st->nat; a++) {
            node->status_name[s][n] = st->at[a].name;
            node->status_val[s][n++] = (uint8_t)(still && st->at[a].raw >= 0 && where == st->at[a].raw);
        }
        for (int e = 0; e < st->nextra; e++) {
            if (where == st->extra[e].raw) {
                node->status_name[s][n] = st->extra[e].name;
                node->status_val[s][n++] = (uint8_t)still;
            }
        }
    }
    node->status_nsig[s] = n;
}

static int same_status(const plc_node *node, int s, const plc_frame *f) {
    const plc_message *m = &plc_messages[f->message];
    for (int i = 0; i < m->nsignals; i++) {
        if (i != m->counter && i != m->crc && node->status_raw[s][i] != f->raw[i]) {
            return 0;
        }
    }
    return 1;
}

/* ---- outputs ---------------------------------------------------------------------------------- */

static void send_command(plc_node *node, const int64_t *raw) {
    const plc_plan *p = node->plan;
    memcpy(node->command_frame, raw, sizeof node->command_frame);
    node->has_command_frame = 1;
    node->command_sent_at = node->command_resent_at = node->now;
    node->has_command_sent = 1;
    int64_t copy[PLC_MAXSIG];
    memcpy(copy, node->command_frame, sizeof copy);
    plc_send(node, p->msg_command, copy);
}

static void command(plc_node *node, const int64_t *cmd) {
    const plc_plan *p = node->plan;
    node->command_seq = node->command_seq % 255 + 1;
    node->last_command = cmd;
    int64_t raw[PLC_MAXSIG];
    memcpy(raw, cmd, sizeof raw);
    raw[p->command_seq_sig] = node->command_seq;
    send_command(node, raw);
    node->ctl_sig[p->done_signal] = 0;
    plc_set_signal(node, p->done_signal, 0);
}


static void report(plc_node *node, int g, int seq) {
    const plc_plan *p = node->plan;
    int m = p->msg_report;
    int64_t raw[PLC_MAXSIG] = {0};
    node->reports_sent++;
    int state = plc_signal_index(m, "State");
    raw[state] = plc_choice(m, state, "enabled");
    raw[plc_signal_index(m, "GlobalId")] = p->globals[g].number;
    raw[plc_signal_index(m, "Sequence")] = seq;
    raw[plc_signal_index(m, "Part")] = 0;
    plc_send(node, m, raw);
}

static void send_sync(plc_node *node, int g, const char *kind, int seq) {
    const plc_plan *p = node->plan;
    int m = p->msg_sync;
    int64_t raw[PLC_MAXSIG] = {0};
    int k = plc_signal_index(m, "Kind");
    raw[k] = plc_choice(m, k, kind);
    raw[plc_signal_index(m, "SyncId")] = p->globals[g].number;
    raw[plc_signal_index(m, "Peer")] = p->globals[g].peer_node;
    raw[plc_signal_index(m, "Interlocks")] = 0;
    raw[plc_signal_index(m, "Sequence")] = seq;
    plc_send(node, m, raw);
}

static void after(plc_node *node, int k, const char *gid, const plc_bits *marking) {
    plc_fired(node, k, gid, marking);
    const plc_transition *t = &node->plan->transitions[k];
    for (int c = 0; c < t->ncommands; c++) {
        command(node, t->commands[c]);
    }
}

static void commit(plc_node *node, int g) {
    const plc_global *spec = &node->plan->globals[g];
    if (!plc_fire_promised(node, spec->part)) {
        plc_fault(node, "internal"); /* a broken reservation: the scan fails */
        node->aborted = 1;
        return;
    }
    plc_bits marking = node->marking;
    after(node, spec->part, spec->gid, &marking);
}

/* ParticipantSide._fired */
static void part_fired(plc_node *node, int g) {
    node->fired_seq[g] = plc_next_seq(node->fired_seq[g]);
    node->pending_seq[g] = 0;
    uint64_t conflicts = node->plan->globals[g].conflicts;
    for (int o = 0; o < node->plan->nglobals; o++) {
        if (conflicts >> o & 1u) {
            node->pending_seq[o] = 0;
        }
    }
}

static int on_fire(plc_node *node, int g, int64_t seq) {
    if (!node->pending_seq[g] || node->pending_seq[g] != seq) {
        return 0;
    }
    part_fired(node, g);
    return 1;
}

/* ---- health ----------------------------------------------------------------------------------- */

static void check_command(plc_node *node, double now, const int64_t *own) {
    const plc_plan *p = node->plan;
    if (!node->has_command_sent || node->completed_seq == node->command_seq) {
        return;
    }
    if (now - node->command_sent_at > p->command_timeout_s) {
        plc_fault(node, "stall");
        return;
    }
    int seq = p->status[p->own_status].seq_sig;
    int taken = own != NULL && own[seq] == node->command_seq;
    if (!taken && node->has_command_frame && now - node->command_resent_at >= p->retry_s) {
        node->command_resent_at = now;
        int64_t raw[PLC_MAXSIG];
        memcpy(raw, node->command_frame, sizeof raw);
        plc_send(node, p->msg_command, raw);
    }
}

static const int64_t *own_status(const plc_node *node) {
    int s = node->plan->own_status;
    return s >= 0 && node->have_status[s] ? node->status_raw[s] : NULL;
}

static void check_device(plc_node *node, double now) {
    const plc_plan *p = node->plan;
    if (node->state != ST_RUN) {
        return;
    }
    const int64_t *own = own_status(node);
    if (own != NULL) {
        const plc_status *st = &p->status[p->own_status];
        int64_t state = own[st->state_sig];
        int error = st->state_raw[ERROR] >= 0 && state == st->state_raw[ERROR];
        int fault = st->state_raw[FAULT] >= 0 && state == st->state_raw[FAULT];
        if (error || fault) {
            int64_t internal = plc_choice(st->machine_message, st->error_sig, "internal");
            plc_fault(node, error ? "refused"
                            : (internal >= 0 && own[st->error_sig] == internal) ? "internal" : "interlock");
            return;
        }
    }
    if (node->has_last_status && now - node->last_status_at > p->device_silence_s) {
        plc_fault(node, "silent");
        return;
    }
    check_command(node, now, own);
}

static void reset(plc_node *node, double now) {
    const plc_plan *p = node->plan;
    node->reset_requested = 0;
    if (node->state != ST_FAULT) {
        return;
    }
    const int64_t *unfinished = node->completed_seq != node->command_seq ? node->last_command : NULL;
    node->command_seq = node->command_seq % 255 + 1;
    int64_t raw[PLC_MAXSIG];
    memcpy(raw, p->reset_command, sizeof raw);
    raw[p->command_seq_sig] = node->command_seq;
    send_command(node, raw);
    node->state = ST_RUN;
    node->last_status_at = now;
    node->has_last_status = 1;
    /* the device drops what it was executing: given again once it has done the reset */
    node->again = unfinished;
}

void plc_machine_resume(plc_node *node) {
    node->last_status_at = node->now;
    node->has_last_status = 1;
    if (node->has_command_sent) {
        node->command_sent_at = node->command_resent_at = node->now;
    }
}

void plc_machine_heartbeat_counts(const plc_node *node, int64_t *reports, int64_t *fires, int *fresh) {
    *reports = (int64_t)(node->reports_sent % 256);
    *fires = (int64_t)(node->fires_done % 256);
    int any = 0;
    for (int g = 0; g < node->plan->nglobals; g++) {
        any |= node->fired_seq[g] != 0;
    }
    *fresh = node->reports_sent == 0 && node->fires_done == 0 && !any;
}

/* ---- the scan --------------------------------------------------------------------------------- */

void plc_machine_scan(plc_node *node, const plc_frame *frames, int n) {
    const plc_plan *p = node->plan;
    double now = node->now;
    int fires[PLC_QUEUE], releases[PLC_QUEUE], syncs[PLC_QUEUE];
    int nfires = 0, nreleases = 0, nsyncs = 0;
    for (int i = 0; i < n; i++) {
        const plc_frame *f = &frames[i];
        int m = f->message;
        int s = status_of_message(p, m);
        if (s >= 0) {
            if (!node->have_status[s] || !same_status(node, s, f)) {
                if (!node->have_status[s]) {
                    node->status_order[node->nstatus_order++] = s;
                }
                node->have_status[s] = 1;
                memcpy(node->status_raw[s], f->raw, sizeof node->status_raw[s]);
                status_signals(node, s);
            }
            if (s == p->own_status) {
                node->last_status_at = now;
                node->has_last_status = 1;
            }
        } else if (m == p->msg_fire_in) {
            fires[nfires++] = i;
        } else if (m == p->msg_release_in) {
            releases[nreleases++] = i;
        } else if (m == p->msg_resync_in) {
            if (f->raw[plc_signal_index(m, "Node")] == p->node_id) {
                node->resync = 1;
            }
        } else if (peer_of_message(p, m) >= 0) {
            if (f->raw[plc_signal_index(m, "Peer")] == p->node_id) {
                syncs[nsyncs++] = i;
            }
        }
    }

    /* the input image's signals, in the order Python's dict has them */
    int names[PLC_NSIGNALS_MAX + 1];
    uint8_t values[PLC_NSIGNALS_MAX + 1];
    int count = 0;
    for (int o = 0; o < node->nstatus_order; o++) {
        int s = node->status_order[o];
        for (int j = 0; j < node->status_nsig[s]; j++) {
            names[count] = node->status_name[s][j];
            values[count++] = node->status_val[s][j];
        }
    }
    const int64_t *own = own_status(node);
    int done = 0;
    if (own != NULL) {
        const plc_status *st = &p->status[p->own_status];
        done = st->state_raw[DONE] >= 0 && own[st->state_sig] == st->state_raw[DONE] &&
               own[st->seq_sig] == node->command_seq;
        if (done && node->again != NULL) {
            /* the reset is done: the interrupted command goes again, and `done` waits for it */
            const int64_t *again = node->again;
            node->again = NULL;
            command(node, again);
            done = 0;
        }
    }
    if (done && node->completed_seq != node->command_seq) {
        node->completed_seq = node->command_seq;
    }
    int placed = 0;
    for (int j = 0; j < count; j++) {
        if (names[j] == p->done_signal) {
            values[j] = (uint8_t)done;
            placed = 1;
        }
    }
    if (!placed) {
        names[count] = p->done_signal;
        values[count++] = (uint8_t)done;
    }
    for (int j = 0; j < count; j++) {
        if (node->ctl_sig[names[j]] != values[j]) {
            node->ctl_sig[names[j]] = (int8_t)values[j];
            plc_set_signal(node, names[j], values[j]);
            node->out.gate(node->out.ctx, now, names[j], values[j]);
        }
    }
    check_device(node, now);
    if (node->reset_requested) {
        reset(node, now);
    }

    /* decisions first: they concern tokens reserved in earlier scans */
    for (int i = 0; i < nfires; i++) {
        const plc_frame *f = &frames[fires[i]];
        int g = plc_global_by_number(p, f->raw[plc_signal_index(f->message, "GlobalId")]);
        if (g >= 0 && p->globals[g].part >= 0) {
            if (on_fire(node, g, f->raw[plc_signal_index(f->message, "Sequence")])) {
                node->fires_done++;
                commit(node, g);
                if (node->aborted) {
                    return;
                }
            }
        }
    }
    if (node->resync) {
        node->resync = 0; /* kept until served, as the Python controller keeps it */
        /* pending coordinated reports, in the order they were made */
        int order[PLC_NGLOBALS_MAX];
        int no = 0;
        for (int g = 0; g < p->nglobals; g++) {
            if (node->pending_seq[g] && p->globals[g].role == ROLE_PARTICIPANT) {
                int at = no++;
                while (at > 0 && node->pending_order[order[at - 1]] > node->pending_order[g]) {
                    order[at] = order[at - 1];
                    at--;
                }
                order[at] = g;
            }
        }
        for (int i = 0; i < no; i++) {
            report(node, order[i], node->pending_seq[order[i]]);
        }
    }
    for (int i = 0; i < nreleases; i++) {
        const plc_frame *f = &frames[releases[i]];
        int g = plc_global_by_number(p, f->raw[plc_signal_index(f->message, "GlobalId")]);
        int64_t seq = f->raw[plc_signal_index(f->message, "Sequence")];
        if (g >= 0 && p->globals[g].part >= 0 && node->pending_seq[g] && node->pending_seq[g] == seq) {
            node->pending_seq[g] = 0;
        }
    }
    for (int i = 0; i < nsyncs; i++) {
        const plc_frame *f = &frames[syncs[i]];
        int m = f->message;
        int g = plc_global_by_number(p, f->raw[plc_signal_index(m, "SyncId")]);
        if (g < 0 || p->globals[g].part < 0) {
            continue;
        }
        int64_t seq = f->raw[plc_signal_index(m, "Sequence")];
        int kind_sig = plc_signal_index(m, "Kind");
        int64_t kind = f->raw[kind_sig];
        if (kind == plc_choice(m, kind_sig, "request")) {
            if (seq == node->fired_seq[g]) {
                send_sync(node, g, "reply", (int)seq);
            } else if (seq == plc_next_seq(node->fired_seq[g])) {
                node->requests[g] = (int)seq;
            }
        } else if (kind == plc_choice(m, kind_sig, "reply")) {
            if (on_fire(node, g, seq)) {
                commit(node, g);
                if (node->aborted) {
                    return;
                }
            }
        }
    }

    if (node->state != ST_RUN) {
        return;
    }
    uint8_t skip[PLC_NTRANS_MAX];
    memset(skip, 0, sizeof skip);
    plc_bits used;
    memset(&used, 0, sizeof used);
    for (int g = 0; g < p->nglobals; g++) {
        int part = p->globals[g].part;
        if (part >= 0) {
            skip[part] = 1;
            if (node->pending_seq[g]) {
                for (int w = 0; w < PLC_NW; w++) {
                    used.w[w] |= p->transitions[part].touch.w[w];
                }
            }
        }
    }
    int fired[PLC_NTRANS_MAX];
    plc_bits markings[PLC_NTRANS_MAX];
    int nfired = 0;
    plc_engine_scan(node, skip, &used, fired, markings, &nfired);
    for (int i = 0; i < nfired; i++) {
        after(node, fired[i], NULL, &markings[i]);
    }
    /* responder_ready on the fireable set after the scan */
    int ready[PLC_NGLOBALS_MAX], ready_seq[PLC_NGLOBALS_MAX];
    int nready = 0;
    for (int i = 0; i < p->nglobals; i++) {
        int g = p->globals_by_gid[i];
        if (node->requests[g] && p->globals[g].part >= 0 && plc_fireable(node, p->globals[g].part) &&
            node->requests[g] == plc_next_seq(node->fired_seq[g])) {
            ready[nready] = g;
            ready_seq[nready++] = node->requests[g];
        }
    }
    for (int i = 0; i < nready; i++) {
        int g = ready[i];
        node->requests[g] = 0;
        part_fired(node, g);
        commit(node, g);
        if (node->aborted) {
            return;
        }
        send_sync(node, g, "reply", ready_seq[i]);
    }
    /* to_announce */
    int announce[PLC_NGLOBALS_MAX], announce_seq[PLC_NGLOBALS_MAX];
    int nannounce = 0;
    for (int g = 0; g < p->nglobals; g++) {
        const plc_global *spec = &p->globals[g];
        if (spec->part < 0 || spec->role == ROLE_RESPONDER) {
            continue;
        }
        if (!node->pending_seq[g]) {
            if (plc_fireable(node, spec->part)) {
                int seq = plc_next_seq(node->fired_seq[g]);
                node->pending_seq[g] = seq;
                node->pending_since[g] = now;
                node->pending_order[g] = ++node->pending_counter;
                announce[nannounce] = g;
                announce_seq[nannounce++] = seq;
            }
        } else if (spec->role == ROLE_INITIATOR && now - node->pending_since[g] >= p->retry_s) {
            node->pending_since[g] = now;
            announce[nannounce] = g;
            announce_seq[nannounce++] = node->pending_seq[g];
        }
    }
    for (int i = 0; i < nannounce; i++) {
        if (p->globals[announce[i]].coordinated) {
            report(node, announce[i], announce_seq[i]);
        } else {
            send_sync(node, announce[i], "request", announce_seq[i]);
        }
    }
}
