/* What every controller has (plcnet/control/node.py), its engine (plcnet/net/engine.py,
 * arbitration.py: evaluated in full, which equals the incremental evaluation) and its endpoint
 * (plcnet/fieldbus/endpoint.py, e2e.py, crc.py: CRC-8 SAE J1850 over the data id and the data). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "node.h"

#define COUNTER_MODULO 16
#define COUNTER_GAP 4 /* NODE_COUNTER_GAP */
#define STARTS_MODULO 16

static const char *const STATE_NAMES[] = {"init", "run", "hold", "fault", "stop"};

/* ---- CRC-8 ------------------------------------------------------------------------------------ */

static uint8_t crc_table[256];

static void crc_init(void) {
    for (int byte = 0; byte < 256; byte++) {
        unsigned crc = (unsigned)byte;
        for (int i = 0; i < 8; i++) {
            crc = (crc & 0x80u) ? ((crc << 1) ^ 0x1Du) & 0xFFu : (crc << 1) & 0xFFu;
        }
        crc_table[byte] = (uint8_t)crc;
    }
}

static uint8_t frame_crc(const plc_message *m, const uint8_t *data, int len) {
    uint8_t state = m->crc_start;
    for (int i = 0; i < len; i++) {
        if (i != m->crc_byte) {
            state = crc_table[state ^ data[i]];
        }
    }
    return (uint8_t)(state ^ 0xFFu);
}

/* ---- tables ----------------------------------------------------------------------------------- */

int plc_signal_index(int message, const char *name) {
    const plc_message *m = &plc_messages[message];
    for (int i = 0; i < m->nsignals; i++) {
        if (strcmp(m->signals[i].name, name) == 0) {
            return i;
        }
    }
    return -1;
}

int64_t plc_choice(int message, int signal, const char *name) {
    const plc_signal *s = &plc_messages[message].signals[signal];
    for (int i = 0; i < s->nchoices; i++) {
        if (strcmp(s->choices[i].name, name) == 0) {
            return s->choices[i].value;
        }
    }
    return -1;
}


int64_t plc_state_raw(const plc_node *node, int message, int state) {
    (void)node;
    return plc_choice(message, plc_signal_index(message, "State"), STATE_NAMES[state]);
}

int plc_next_seq(int seq) { return seq % 255 + 1; }

int plc_global_by_number(const plc_plan *p, int64_t number) {
    for (int g = 0; g < p->nglobals; g++) {
        if (p->globals[g].number == number) {
            return g;
        }
    }
    return -1;
}

/* ---- bits ------------------------------------------------------------------------------------- */

static int bit(const plc_bits *b, int i) { return (int)(b->w[i / 64] >> (i % 64) & 1u); }

/* ---- engine ----------------------------------------------------------------------------------- */

int plc_fireable(const plc_node *node, int k) {
    const plc_transition *t = &node->plan->transitions[k];
    for (int i = 0; i < PLC_NW; i++) {
        if ((t->pre.w[i] & ~node->marking.w[i]) || (t->out_only.w[i] & node->marking.w[i])) {
            return 0;
        }
    }
    for (int g = 0; g < t->ngates; g++) {
        if (node->sig[t->gates[g].signal] == t->gates[g].stopping) {
            return 0;
        }
    }
    return 1;
}

static void rerank(plc_node *node, int r) {
    const plc_plan *p = node->plan;
    int base = p->rotation_base[r], size = p->rotation_size[r];
    for (int k = 0; k < size; k++) {
        int rank = base + ((k - node->last_winner[r] - 1) % size + size) % size;
        node->rank[base + k] = rank;
        node->by_rank[rank] = base + k;
    }
}

static void arbiter_fired(plc_node *node, int k) {
    int r = node->block_of[k];
    if (r >= 0) {
        node->last_winner[r] = k - node->plan->rotation_base[r];
        rerank(node, r);
    }
}

int plc_choose(const plc_node *node, const int *candidates, int n) {
    int best = -1;
    for (int i = 0; i < n; i++) {
        if (best < 0 || node->rank[candidates[i]] < node->rank[best]) {
            best = candidates[i];
        }
    }
    return best;
}

static void flip(plc_node *node, int k) {
    const plc_transition *t = &node->plan->transitions[k];
    for (int i = 0; i < PLC_NW; i++) {
        node->marking.w[i] ^= t->flip.w[i];
    }
}

void plc_engine_scan(plc_node *node, const uint8_t *skip, const plc_bits *used0, int *fired, plc_bits *markings,
                     int *nfired) {
    uint8_t fireable[PLC_NTRANS_MAX];
    int ntrans = node->plan->ntrans;
    for (int k = 0; k < ntrans; k++) {
        fireable[k] = (uint8_t)plc_fireable(node, k);
    }
    plc_bits used = *used0;
    int n = 0;
    for (int r = 0; r < ntrans; r++) {
        int k = node->by_rank[r];
        if (!fireable[k] || skip[k]) {
            continue;
        }
        const plc_transition *t = &node->plan->transitions[k];
        int clash = 0;
        for (int i = 0; i < PLC_NW; i++) {
            clash |= (t->touch.w[i] & used.w[i]) != 0;
        }
        if (clash) {
            continue;
        }
        for (int i = 0; i < PLC_NW; i++) {
            used.w[i] |= t->touch.w[i];
        }
        flip(node, k);
        markings[n] = node->marking;
        fired[n++] = k;
    }
    /* each rotation turns past its first winner of the scan */
    uint8_t turned[PLC_NROT_MAX + 1];
    memset(turned, 0, sizeof turned);
    for (int i = 0; i < n; i++) {
        int b = node->block_of[fired[i]];
        if (b >= 0 && !turned[b]) {
            turned[b] = 1;
            node->last_winner[b] = fired[i] - node->plan->rotation_base[b];
            rerank(node, b);
        }
    }
    *nfired = n;
}

int plc_fire_promised(plc_node *node, int k) {
    const plc_transition *t = &node->plan->transitions[k];
    for (int i = 0; i < PLC_NW; i++) {
        if ((node->marking.w[i] & t->pre.w[i]) != t->pre.w[i] || (node->marking.w[i] & t->out_only.w[i])) {
            return 0;
        }
    }
    flip(node, k);
    arbiter_fired(node, k);
    return 1;
}

void plc_set_signal(plc_node *node, int signal, int value) { node->sig[signal] = (uint8_t)(value != 0); }

/* ---- outputs ---------------------------------------------------------------------------------- */

void plc_send(plc_node *node, int message, int64_t *raw) {
    const plc_message *m = &plc_messages[message];
    uint8_t data[8] = {0};
    raw[m->counter] = node->tx_counter[message];
    raw[m->crc] = 0;
    plc_pack(message, raw, data);
    data[m->crc_byte] = frame_crc(m, data, m->length);
    node->tx_counter[message] = (uint8_t)((node->tx_counter[message] + 1) % COUNTER_MODULO);
    node->out.frame(node->out.ctx, node->now, m->id, data, m->length);
}

static int conformance_ok(const plc_node *node, const plc_bits *marking) {
    const plc_plan *p = node->plan;
    for (int i = 0; i < p->ninvariants; i++) {
        const plc_invariant *inv = &p->invariants[i];
        int64_t total = 0;
        for (int j = 0; j < inv->nterms; j++) {
            if (bit(marking, inv->places[j])) {
                total += inv->weights[j];
            }
        }
        if (total != inv->value) {
            return 0;
        }
    }
    return 1;
}

void plc_fired(plc_node *node, int k, const char *gid, const plc_bits *marking) {
    node->firings++;
    node->out.fire(node->out.ctx, node->now, k, gid, marking);
    if (!conformance_ok(node, marking)) {
        plc_fault(node, "internal");
    }
}

void plc_fault(plc_node *node, const char *code) {
    if (node->state == ST_FAULT) {
        return;
    }
    const plc_plan *p = node->plan;
    node->state = ST_FAULT;
    node->faults++;
    int m = p->msg_fault;
    int64_t raw[PLC_MAXSIG] = {0};
    raw[plc_signal_index(m, "Node")] = p->node_id;
    raw[plc_signal_index(m, "Code")] = plc_choice(m, plc_signal_index(m, "Code"), code);
    raw[plc_signal_index(m, "Detail")] = 0;
    plc_send(node, m, raw);
    plc_run_heartbeat(node);
    if (p->is_system) {
        plc_system_after_fault(node);
    }
}

/* Python's round(x, 1): the correctly rounded one-decimal text of x, read back. */
static double round1(double x) {
    char text[64];
    snprintf(text, sizeof text, "%.1f", x);
    double v;
    sscanf(text, "%lf", &v);
    return v;
}

void plc_run_heartbeat(plc_node *node) {
    if (node->suspended) {
        return;
    }
    const plc_plan *p = node->plan;
    int m = p->msg_heartbeat;
    int64_t raw[PLC_MAXSIG] = {0};
    double late = node->lateness_max_s * 1e3;
    if (late > 6553.5) {
        late = 6553.5;
    }
    double value = round1(late);
    int64_t reports = 0, fires = 0;
    int fresh = 1;
    if (p->is_system) {
        fresh = plc_system_fresh(node);
    } else {
        plc_machine_heartbeat_counts(node, &reports, &fires, &fresh);
    }
    raw[plc_signal_index(m, "State")] = plc_state_raw(node, m, node->state);
    raw[plc_signal_index(m, "Lateness")] = (int64_t)nearbyint((value - PLC_LATENESS_OFFSET) / PLC_LATENESS_SCALE);
    raw[plc_signal_index(m, "Overruns")] = node->overruns < 255 ? (int64_t)node->overruns : 255;
    raw[plc_signal_index(m, "Reports")] = reports;
    raw[plc_signal_index(m, "Fires")] = fires;
    raw[plc_signal_index(m, "Starts")] = 0 % STARTS_MODULO;
    raw[plc_signal_index(m, "Fresh")] = fresh;
    plc_send(node, m, raw);
}

/* ---- life cycle ------------------------------------------------------------------------------- */

void plc_init(plc_node *node, const plc_plan *plan, plc_out out) {
    memset(node, 0, sizeof *node);
    crc_init();
    node->plan = plan;
    node->out = out;
    node->state = ST_INIT;
    node->marking = plan->initial;
    for (int k = 0; k < plan->ntrans; k++) {
        node->rank[k] = k;
        node->by_rank[k] = k;
        node->block_of[k] = -1;
    }
    for (int r = 0; r < plan->nrotations; r++) {
        node->last_winner[r] = -1;
        for (int j = 0; j < plan->rotation_size[r]; j++) {
            node->block_of[plan->rotation_base[r] + j] = r;
        }
        rerank(node, r);
    }
    for (int i = 0; i < 2048; i++) {
        node->by_id[i] = -1;
    }
    for (int m = 0; m < PLC_NMESSAGES; m++) {
        node->by_id[plc_messages[m].id] = m;
        node->rx_counter[m] = -1;
    }
    for (int i = 0; i < plan->nreads; i++) {
        node->reads[plan->reads[i]] = 1;
    }
    for (int s = 0; s < plan->nsignals; s++) {
        node->ctl_sig[s] = -1;
    }
}

void plc_start(plc_node *node, double at) {
    node->state = ST_RUN;
    node->now = at;
    node->started_at = at;
}

int plc_reads(const plc_node *node, uint32_t id) { return id < 2048 && node->reads[id]; }

void plc_deliver(plc_node *node, uint32_t id, const uint8_t *data, int len) {
    if (node->qlen >= PLC_QUEUE) {
        node->out.fail(node->out.ctx, "more frames delivered than a scan takes (" "4096" ")");
        node->failed = 1;
        return;
    }
    plc_raw_frame *f = &node->queue[(node->qhead + node->qlen) % PLC_QUEUE];
    f->id = id;
    f->len = (uint8_t)(len > 8 ? 8 : len);
    memcpy(f->data, data, f->len);
    node->qlen++;
}

static int take(plc_node *node, plc_raw_frame *f) {
    if (!node->qlen) {
        return 0;
    }
    *f = node->queue[node->qhead];
    node->qhead = (node->qhead + 1) % PLC_QUEUE;
    node->qlen--;
    return 1;
}

/* The endpoint's checks: 1 and the frame, or 0 with the reason reported. */
static int decode(plc_node *node, const plc_raw_frame *f, plc_frame *out) {
    int m = node->by_id[f->id];
    const char *reason = NULL;
    if (m < 0) {
        reason = "unknown_id";
    } else if (f->len != plc_messages[m].length) {
        reason = "wrong_length";
    } else {
        const plc_message *msg = &plc_messages[m];
        plc_unpack(m, f->data, out->raw);
        out->message = m;
        if (out->raw[msg->crc] != frame_crc(msg, f->data, f->len)) {
            reason = "bad_crc";
        } else {
            int counter = (int)out->raw[msg->counter];
            int last = node->rx_counter[m];
            if (last >= 0) {
                int step = ((counter - last) % COUNTER_MODULO + COUNTER_MODULO) % COUNTER_MODULO;
                if (step == 0) {
                    reason = "repeated_counter";
                } else {
                    node->rx_counter[m] = (int16_t)counter;
                    if (step > COUNTER_GAP) {
                        reason = "skipped_counter";
                    }
                }
            } else {
                node->rx_counter[m] = (int16_t)counter;
            }
        }
    }
    if (reason != NULL) {
        node->out.reject(node->out.ctx, node->now, reason, f->id, f->data, f->len);
        return 0;
    }
    return 1;
}

void plc_scan(plc_node *node, double at, int reset, double late, uint64_t skipped, int overrun) {
    node->now = at;
    if (reset) {
        node->reset_requested = 1;
    }
    if (node->suspended) {
        return;
    }
    int n = 0;
    plc_raw_frame f;
    while (take(node, &f)) {
        if (!plc_reads(node, f.id)) {
            continue; /* the acceptance filter */
        }
        if (decode(node, &f, &node->image[n])) {
            n++;
        }
    }
    node->scans++;
    if (late > node->lateness_max_s) {
        node->lateness_max_s = late;
    }
    node->overruns += (uint64_t)(overrun != 0);
    node->skipped += skipped;
    if (late > node->plan->watchdog_s && node->state == ST_RUN) {
        plc_fault(node, "scan_overrun");
    }
    node->aborted = 0;
    if (node->plan->is_system) {
        plc_system_scan(node, node->image, n);
    } else {
        plc_machine_scan(node, node->image, n);
    }
}

void plc_heartbeat(plc_node *node, double at) {
    node->now = at;
    plc_run_heartbeat(node);
}

void plc_advance(plc_node *node, double until) {
    /* a controller keeps no timers of its own: time passes */
    if (until > node->now) {
        node->now = until;
    }
}

void plc_crash(plc_node *node, double at) {
    node->now = at;
    node->suspended = 1;
}

void plc_resume(plc_node *node, double at) {
    node->now = at;
    if (!node->suspended) {
        return;
    }
    node->suspended = 0;
    plc_drop(node, at);
    if (!node->plan->is_system) {
        plc_machine_resume(node);
    }
}

/* What was delivered is dropped unread and the senders' counters forgotten (what queued before
   the controller started, or while it was silent). */
void plc_drop(plc_node *node, double at) {
    node->now = at;
    node->qlen = 0;
    node->qhead = 0;
    for (int m = 0; m < PLC_NMESSAGES; m++) {
        node->rx_counter[m] = -1;
    }
}
