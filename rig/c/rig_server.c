/* workbench-rig: a reference rig side of the workbench rig protocol, version 2 (rig/PROTOCOL.md).
 *
 * Portable C99 + POSIX sockets, libc and libm only. It serves one controlling client at a time
 * (a second one gets `busy` at once), runs its own safety checks on every sample (force,
 * pressure, stroke, non-finite; limits from the command line, a client can only tighten them),
 * and goes to the safe state - duty ramped to 0 at --stop-ramp-per-s, reported in a
 * `safety_stop` frame - on a breach, on silence (real-time pace: no command for --watchdog-s;
 * lockstep: for --idle-timeout-s) and when the client vanishes. The plant is behind the hook in
 * plant.h (the example: a linear P2 model). It binds loopback only and has no token support:
 * put it behind an SSH tunnel to reach it from elsewhere.
 *
 * Build: make. Run: ./workbench-rig --port 0  (prints tcp://127.0.0.1:PORT when listening).
 */
#define _POSIX_C_SOURCE 200809L

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "json.h"
#include "plant.h"

#define PROTOCOL_NAME "workbench-rig"
#define PROTOCOL_VERSION 2
#define MAX_FRAME_BYTES 65536

typedef struct {
    double force_max_n, force_min_n, pressure_max_pa, stroke_min_m, stroke_max_m;
} limits;

typedef struct {
    char host[64];
    int port;
    int realtime;
    double k, t1, t2, ts, noise_n, quantum_n;
    limits lim;
    double watchdog_s, idle_timeout_s, handshake_timeout_s, stop_ramp_per_s;
    long max_connections;
} config;

typedef struct {
    int fd;
    int listener;   /* polled while a session runs: newcomers get `busy` */
    unsigned char buf[4 + MAX_FRAME_BYTES];
    size_t n;
    char peer[80];
} conn;

typedef struct {
    const config *cfg;
    conn *c;
    plant p;
    limits lim;
    double watchdog_s;
    int started, safe;
    long long k;          /* last sample sent */
    double applied;       /* duty held now */
    long n_commands, n_missing, n_late;
} session;

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void logf_(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "workbench-rig: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

/* --- frames ------------------------------------------------------------------------------- */

static int send_all(int fd, const void *data, size_t n) {
    const char *p = data;
    while (n > 0) {
        ssize_t w = send(fd, p, n, 0);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return -1;
        p += w;
        n -= (size_t)w;
    }
    return 0;
}

static int send_frame(conn *c, json_writer *w) {
    jw_close(w);
    if (w->failed || w->len > MAX_FRAME_BYTES) return -1;
    unsigned char head[4] = {(unsigned char)(w->len >> 24), (unsigned char)(w->len >> 16),
                             (unsigned char)(w->len >> 8), (unsigned char)w->len};
    if (send_all(c->fd, head, 4) || send_all(c->fd, w->buf, w->len)) return -1;
    return 0;
}

static void send_error(conn *c, const char *reason, const char *message) {
    json_writer w = {0};
    jw_begin(&w);
    jw_str(&w, "type", "error");
    jw_str(&w, "reason", reason);
    jw_str(&w, "message", message);
    send_frame(c, &w);
    jw_free(&w);
    logf_("client %s: %s: %s", c->peer, reason, message);
}

static void refuse_busy(int listener) {
    int fd = accept(listener, NULL, NULL);
    if (fd < 0) return;
    conn tmp;
    tmp.fd = fd;
    snprintf(tmp.peer, sizeof tmp.peer, "(second client)");
    send_error(&tmp, "busy", "another client controls the rig");
    close(fd);
}

enum { R_FRAME = 1, R_TIMEOUT = 0, R_CLOSED = -1, R_OVERSIZED = -2, R_BAD = -3 };

/* The next frame into doc, waiting until `deadline` (monotonic s). */
static int recv_frame(conn *c, double deadline, json_doc *doc) {
    for (;;) {
        if (c->n >= 4) {
            size_t len = ((size_t)c->buf[0] << 24) | ((size_t)c->buf[1] << 16) | ((size_t)c->buf[2] << 8) | c->buf[3];
            if (len > MAX_FRAME_BYTES) return R_OVERSIZED;
            if (c->n >= 4 + len) {
                int bad = json_parse(doc, (const char *)c->buf + 4, len);
                memmove(c->buf, c->buf + 4 + len, c->n - 4 - len);
                c->n -= 4 + len;
                if (bad) return R_BAD;
                int t = json_get(doc, 0, "type");
                if (t < 0 || doc->nodes[t].type != J_STR) {
                    snprintf(doc->error, sizeof doc->error, "frame is not a JSON object with a string 'type'");
                    return R_BAD;
                }
                return R_FRAME;
            }
        }
        double remaining = deadline - now_s();
        if (remaining <= 0) return R_TIMEOUT;
        struct pollfd fds[2] = {{c->fd, POLLIN, 0}, {c->listener, POLLIN, 0}};
        int nfds = c->listener >= 0 ? 2 : 1;
        int ms = (int)ceil(remaining * 1000.0);
        int r = poll(fds, (nfds_t)nfds, ms > 0 ? ms : 1);
        if (r < 0 && errno == EINTR) continue;
        if (r < 0) return R_CLOSED;
        if (nfds == 2 && (fds[1].revents & POLLIN)) refuse_busy(c->listener);
        if (fds[0].revents & (POLLIN | POLLHUP | POLLERR)) {
            ssize_t got = recv(c->fd, c->buf + c->n, sizeof c->buf - c->n, 0);
            if (got < 0 && errno == EINTR) continue;
            if (got <= 0) return R_CLOSED;
            c->n += (size_t)got;
        }
    }
}

static const char *type_of(const json_doc *doc) { return doc->nodes[json_get(doc, 0, "type")].str; }

static int is_number(const json_doc *doc, int i) { return i >= 0 && (doc->nodes[i].type == J_INT || doc->nodes[i].type == J_NUM); }

/* Field types of a client frame; 0 if fine, else -1 with doc->error set. */
static int check_frame(json_doc *doc) {
    const char *t = type_of(doc);
    int i;
    if (strcmp(t, "hello") == 0) {
        i = json_get(doc, 0, "protocol");
        if (i < 0 || doc->nodes[i].type != J_STR) goto bad;
        i = json_get(doc, 0, "version");
        if (i < 0 || doc->nodes[i].type != J_INT) goto bad;
        i = json_get(doc, 0, "role");
        if (i >= 0 && doc->nodes[i].type != J_STR) goto bad;
        i = json_get(doc, 0, "setup");
        if (i >= 0) {
            if (doc->nodes[i].type != J_OBJ) goto bad;
            for (int m = 0; m < json_count(doc, i); m++) {
                json_type mt = doc->nodes[json_child(doc, i, m)].type;
                if (mt == J_OBJ || mt == J_ARR) goto bad;
            }
        }
        i = json_get(doc, 0, "limits");
        if (i >= 0) {
            if (doc->nodes[i].type != J_OBJ) goto bad;
            for (int m = 0; m < json_count(doc, i); m++)
                if (!is_number(doc, json_child(doc, i, m))) goto bad;
        }
        return 0;
    }
    if (strcmp(t, "start") == 0) {
        if (is_number(doc, json_get(doc, 0, "preload_n"))) return 0;
        snprintf(doc->error, sizeof doc->error, "start frame: preload_n must be a number");
        return -1;
    }
    if (strcmp(t, "command") == 0) {
        i = json_get(doc, 0, "k");
        if (i < 0 || doc->nodes[i].type != J_INT || !is_number(doc, json_get(doc, 0, "duty"))) {
            snprintf(doc->error, sizeof doc->error, "command frame: k must be an integer, duty a number");
            return -1;
        }
        return 0;
    }
    if (strcmp(t, "close") == 0 || strcmp(t, "auth") == 0) return 0;
    snprintf(doc->error, sizeof doc->error, "unknown frame type '%.40s'", t);
    return -1;
bad:
    snprintf(doc->error, sizeof doc->error, "hello frame with a missing or mistyped field");
    return -1;
}

/* --- the session -------------------------------------------------------------------------- */

static void write_sample(json_writer *w, const rig_sample *s, int held) {
    jw_begin(w);
    jw_str(w, "type", "sample");
    jw_int(w, "k", s->k);
    jw_bool(w, "held", held);
    jw_num(w, "t_s", s->t_s);
    jw_num(w, "duty", s->duty);
    jw_num(w, "force_n", s->force_n);
    jw_num(w, "pressure_a_pa", s->pressure_a_pa);
    jw_num(w, "pressure_b_pa", s->pressure_b_pa);
    jw_num(w, "current_a", s->current_a);
    jw_num(w, "speed_rad_s", s->speed_rad_s);
    jw_num(w, "position_m", s->position_m);
    jw_num(w, "supply_power_w", s->supply_power_w);
}

static int send_sample(session *ss, const rig_sample *s, int held, int safe) {
    json_writer w = {0};
    write_sample(&w, s, held);
    if (safe) jw_bool(&w, "safe", 1);
    if (s->k == 0) jw_num(&w, "equilibrium_duty", s->duty);
    int r = send_frame(ss->c, &w);
    jw_free(&w);
    return r;
}

/* The breached limit of a sample, or NULL; detail gets a sentence. */
static const char *violation(const limits *lim, const rig_sample *s, char *detail, size_t n) {
    double v[9] = {s->t_s, s->duty, s->force_n, s->pressure_a_pa, s->pressure_b_pa, s->current_a,
                   s->speed_rad_s, s->position_m, s->supply_power_w};
    for (int i = 0; i < 9; i++)
        if (!isfinite(v[i])) { snprintf(detail, n, "sample %lld has a non-finite channel", s->k); return "non_finite"; }
    if (s->force_n > lim->force_max_n) { snprintf(detail, n, "force %.1f N > %.1f N", s->force_n, lim->force_max_n); return "force_limit"; }
    if (s->force_n < lim->force_min_n) { snprintf(detail, n, "force %.1f N < %.1f N", s->force_n, lim->force_min_n); return "force_limit"; }
    double p = s->pressure_a_pa > s->pressure_b_pa ? s->pressure_a_pa : s->pressure_b_pa;
    if (p > lim->pressure_max_pa) { snprintf(detail, n, "pressure %.4g Pa > %.4g Pa", p, lim->pressure_max_pa); return "pressure_limit"; }
    if (s->position_m < lim->stroke_min_m || s->position_m > lim->stroke_max_m) {
        snprintf(detail, n, "position %.4f m outside [%g, %g] m", s->position_m, lim->stroke_min_m, lim->stroke_max_m);
        return "stroke_limit";
    }
    return NULL;
}

static void send_safety_stop(session *ss, const char *reason, const char *detail, long long k) {
    json_writer w = {0};
    jw_begin(&w);
    jw_str(&w, "type", "safety_stop");
    jw_str(&w, "reason", reason);
    jw_str(&w, "detail", detail);
    jw_int(&w, "k", k);
    send_frame(ss->c, &w);
    jw_free(&w);
    logf_("client %s: safety stop at sample %lld: %s: %s", ss->c->peer, k, reason, detail);
}

/* One step of the safety ramp toward duty 0. */
static void ramp_step(session *ss, int to_client) {
    double step = ss->cfg->stop_ramp_per_s * ss->p.ts_s;
    double a = ss->applied;
    double duty = fabs(a) <= step * (1 + 1e-9) ? 0.0 : a - copysign(step, a);
    rig_sample s;
    plant_step(&ss->p, duty, &s);
    ss->applied = duty;
    ss->k = s.k;
    if (to_client) send_sample(ss, &s, 0, 1);
    if (duty == 0.0) {
        plant_stop(&ss->p);
        logf_("client %s: safe state (duty 0) at sample %lld", ss->c->peer, s.k);
    }
}

static void enter_safe(session *ss, const char *reason, const char *detail, long long k, int to_client) {
    ss->safe = 1;
    if (to_client) send_safety_stop(ss, reason, detail, k);
    else logf_("client %s: safety stop at sample %lld: %s: %s", ss->c->peer, k, reason, detail);
    if (!ss->cfg->realtime) {
        while (ss->applied != 0.0) ramp_step(ss, to_client);
    } else if (!to_client) {  /* the client is gone: ramp at 1/Ts here */
        while (ss->applied != 0.0) {
            struct timespec t = {0, (long)(ss->p.ts_s * 1e9)};
            nanosleep(&t, NULL);
            ramp_step(ss, 0);
        }
    }
}

/* Apply one duty: clip, step, check; -1 if the session must end. */
static int apply(session *ss, double duty, int held) {
    char detail[160];
    if (duty > 1.0) duty = 1.0;
    if (duty < -1.0) duty = -1.0;
    rig_sample s;
    plant_step(&ss->p, duty, &s);
    ss->applied = duty;
    ss->k = s.k;
    const char *why = violation(&ss->lim, &s, detail, sizeof detail);
    if (why) {
        enter_safe(ss, why, detail, s.k, 1);
        return 0;
    }
    return send_sample(ss, &s, held, 0);
}

static void tighten(limits *lim, json_doc *doc, int obj) {
    for (int m = 0; m < json_count(doc, obj); m++) {
        json_node *n = &doc->nodes[json_child(doc, obj, m)];
        double v = n->d;
        if (strcmp(n->key, "force_max_n") == 0 && v < lim->force_max_n) lim->force_max_n = v;
        else if (strcmp(n->key, "force_min_n") == 0 && v > lim->force_min_n) lim->force_min_n = v;
        else if (strcmp(n->key, "pressure_max_pa") == 0 && v < lim->pressure_max_pa) lim->pressure_max_pa = v;
        else if (strcmp(n->key, "stroke_min_m") == 0 && v > lim->stroke_min_m) lim->stroke_min_m = v;
        else if (strcmp(n->key, "stroke_max_m") == 0 && v < lim->stroke_max_m) lim->stroke_max_m = v;
    }
}

static void lim_num(json_writer *w, const char *key, double v) {
    if (isfinite(v)) jw_num(w, key, v); else jw_null(w, key);
}

/* Hello -> welcome; 0 if the session may start. */
static int handshake(session *ss, json_doc *doc) {
    const config *cfg = ss->cfg;
    conn *c = ss->c;
    char msg[200];
    int r = recv_frame(c, now_s() + cfg->handshake_timeout_s, doc);
    if (r == R_TIMEOUT) {
        snprintf(msg, sizeof msg, "no hello within %g s", cfg->handshake_timeout_s);
        send_error(c, "timeout", msg);
        return -1;
    }
    if (r == R_OVERSIZED) { send_error(c, "oversized_frame", "frame above 65536 bytes"); return -1; }
    if (r == R_BAD) { send_error(c, "bad_frame", doc->error); return -1; }
    if (r != R_FRAME) return -1;
    if (check_frame(doc)) { send_error(c, "bad_frame", doc->error); return -1; }
    int i = json_get(doc, 0, "protocol");
    if (strcmp(type_of(doc), "hello") != 0 || strcmp(doc->nodes[i].str, PROTOCOL_NAME) != 0) {
        send_error(c, "bad_handshake", "expected a workbench-rig hello");
        return -1;
    }
    long long version = doc->nodes[json_get(doc, 0, "version")].i;
    if (version != PROTOCOL_VERSION) {
        snprintf(msg, sizeof msg, "client speaks version %lld, server %d", version, PROTOCOL_VERSION);
        send_error(c, "version_mismatch", msg);
        return -1;
    }
    i = json_get(doc, 0, "role");
    if (i >= 0 && strcmp(doc->nodes[i].str, "control") != 0) {
        send_error(c, "bad_request", "this rig side serves role 'control' only");
        return -1;
    }
    ss->p.noise_n = cfg->noise_n;
    ss->p.seed = 0;
    ss->p.stiffness_n_per_m = 0;
    i = json_get(doc, 0, "setup");
    for (int m = 0; i >= 0 && m < json_count(doc, i); m++) {
        json_node *n = &doc->nodes[json_child(doc, i, m)];
        if (strcmp(n->key, "seed") == 0 && n->type == J_INT && n->i >= 0) ss->p.seed = (uint64_t)n->i;
        else if (strcmp(n->key, "stiffness_n_per_m") == 0 && (n->type == J_NUM || n->type == J_INT) && n->d > 0)
            ss->p.stiffness_n_per_m = n->d;
        else if (strcmp(n->key, "noise") == 0 && n->type == J_BOOL) ss->p.noise_n = n->i ? cfg->noise_n : 0.0;
        else {
            snprintf(msg, sizeof msg, "unknown or invalid setup key '%.40s'; this rig accepts seed (int >= 0), "
                     "stiffness_n_per_m (> 0), noise (bool)", n->key);
            send_error(c, "setup_refused", msg);
            return -1;
        }
    }
    ss->lim = cfg->lim;
    i = json_get(doc, 0, "limits");
    if (i >= 0) tighten(&ss->lim, doc, i);
    ss->watchdog_s = cfg->watchdog_s;
    int wd = i >= 0 ? json_get(doc, i, "watchdog_s") : -1;
    if (wd >= 0 && doc->nodes[wd].d > 0 && doc->nodes[wd].d < ss->watchdog_s) ss->watchdog_s = doc->nodes[wd].d;

    char rig_id[96];
    snprintf(rig_id, sizeof rig_id, "c-p2-%g-%g-%g-%g", cfg->k, cfg->t1, cfg->t2, cfg->ts);
    json_writer w = {0};
    jw_begin(&w);
    jw_str(&w, "type", "welcome");
    jw_str(&w, "protocol", PROTOCOL_NAME);
    jw_int(&w, "version", PROTOCOL_VERSION);
    jw_str(&w, "role", "control");
    jw_str(&w, "rig_id", rig_id);
    jw_num(&w, "ts_s", cfg->ts);
    jw_str(&w, "pace", cfg->realtime ? "realtime" : "lockstep");
    jw_int(&w, "max_frame_bytes", MAX_FRAME_BYTES);
    jw_open(&w, "channels");
    jw_str(&w, "t_s", "s"); jw_str(&w, "duty", "1"); jw_str(&w, "force_n", "N");
    jw_str(&w, "pressure_a_pa", "Pa"); jw_str(&w, "pressure_b_pa", "Pa"); jw_str(&w, "current_a", "A");
    jw_str(&w, "speed_rad_s", "rad/s"); jw_str(&w, "position_m", "m"); jw_str(&w, "supply_power_w", "W");
    jw_close(&w);
    jw_open(&w, "limits");
    lim_num(&w, "force_max_n", ss->lim.force_max_n);
    lim_num(&w, "pressure_max_pa", ss->lim.pressure_max_pa);
    lim_num(&w, "stroke_min_m", ss->lim.stroke_min_m);
    lim_num(&w, "stroke_max_m", ss->lim.stroke_max_m);
    jw_null(&w, "watchdog_s");
    lim_num(&w, "force_min_n", ss->lim.force_min_n);
    jw_close(&w);
    jw_num(&w, "watchdog_s", ss->watchdog_s);
    jw_num(&w, "idle_timeout_s", cfg->idle_timeout_s);
    jw_num(&w, "stop_ramp_per_s", cfg->stop_ramp_per_s);
    r = send_frame(c, &w);
    jw_free(&w);
    return r;
}

static int do_start(session *ss, json_doc *doc) {
    char detail[160];
    if (ss->safe) { send_error(ss->c, "safe_state", "the rig is in the safe state; reconnect"); return -1; }
    double preload = doc->nodes[json_get(doc, 0, "preload_n")].d;
    rig_sample s;
    if (plant_start(&ss->p, preload, &s)) {
        snprintf(detail, sizeof detail, "start(%g) failed: the preload needs |duty| > 1", preload);
        send_error(ss->c, "rig_error", detail);
        return -1;
    }
    ss->started = 1;
    ss->k = 0;
    ss->applied = s.duty;
    const char *why = violation(&ss->lim, &s, detail, sizeof detail);
    if (why) { enter_safe(ss, why, detail, 0, 1); return 0; }
    return send_sample(ss, &s, 0, 0);
}

static void do_close(session *ss) {
    plant_stop(&ss->p);
    json_writer w = {0};
    jw_begin(&w);
    jw_str(&w, "type", "bye");
    jw_open(&w, "stats");
    jw_int(&w, "n_commands", ss->n_commands);
    jw_int(&w, "n_commands_missing", ss->n_missing);
    jw_int(&w, "n_commands_late", ss->n_late);
    jw_close(&w);
    send_frame(ss->c, &w);
    jw_free(&w);
}

/* What a received frame does in the session; 1 to go on, 0 to end normally, -1 on error.
 * `duty_out` is set for an accepted command (real-time pace does not apply it at once). */
static int on_frame(session *ss, json_doc *doc, int *got_command, double *duty_out) {
    char msg[160];
    if (check_frame(doc)) { send_error(ss->c, "bad_frame", doc->error); return -1; }
    const char *t = type_of(doc);
    if (strcmp(t, "close") == 0) { do_close(ss); return 0; }
    if (strcmp(t, "start") == 0) return do_start(ss, doc) ? -1 : 1;
    if (strcmp(t, "command") == 0) {
        long long k = doc->nodes[json_get(doc, 0, "k")].i;
        double duty = doc->nodes[json_get(doc, 0, "duty")].d;
        if (!ss->started) { send_error(ss->c, "bad_request", "command before start"); return -1; }
        if (ss->safe) {
            if (ss->cfg->realtime) return 1;  /* in flight when the stop happened: ignored */
            send_error(ss->c, "safe_state", "the rig is in the safe state after a safety stop");
            return -1;
        }
        if (ss->cfg->realtime && k < ss->k) { ss->n_late++; return 1; }
        if (k != ss->k) {
            snprintf(msg, sizeof msg, "command for period %lld, expected %lld", k, ss->k);
            send_error(ss->c, "bad_sequence", msg);
            return -1;
        }
        ss->n_commands++;
        *got_command = 1;
        *duty_out = duty;
        return 1;
    }
    snprintf(msg, sizeof msg, "unexpected message type '%.40s'", t);
    send_error(ss->c, "bad_request", msg);
    return -1;
}

static int frame_error(session *ss, int r, json_doc *doc) {
    if (r == R_OVERSIZED) send_error(ss->c, "oversized_frame", "frame above 65536 bytes");
    else if (r == R_BAD) send_error(ss->c, "bad_frame", doc->error);
    else logf_("client %s closed the connection", ss->c->peer);
    return -1;
}

/* Real-time pace: clocked at 1/Ts. 1 when the safe state is reached (go on waiting), 0/-1 at the end. */
static int realtime_loop(session *ss, json_doc *doc) {
    double ts = ss->p.ts_s;
    long n_watchdog = (long)ceil(ss->watchdog_s / ts - 1e-9);
    if (n_watchdog < 1) n_watchdog = 1;
    double next_tick = now_s() + ts;
    long silent = 0;
    for (;;) {
        int got = 0;
        double duty = 0.0;
        while (!got) {
            if (next_tick - now_s() <= 0) break;
            int r = recv_frame(ss->c, next_tick, doc);
            if (r == R_TIMEOUT) break;
            if (r != R_FRAME) return frame_error(ss, r, doc);
            int is_start = strcmp(type_of(doc), "start") == 0;
            int go = on_frame(ss, doc, &got, &duty);
            if (go <= 0) return go;
            if (is_start) { next_tick = now_s() + ts; silent = 0; }
        }
        double wait = next_tick - now_s();
        if (wait > 0) {
            struct timespec t = {(time_t)wait, (long)((wait - (double)(time_t)wait) * 1e9)};
            nanosleep(&t, NULL);
        }
        if (ss->safe) {
            if (ss->applied == 0.0) return 1;
            ramp_step(ss, 1);
        } else if (!got) {
            ss->n_missing++;
            if (++silent >= n_watchdog) {
                char detail[120];
                snprintf(detail, sizeof detail, "no command for %.3f s (watchdog %g s)", silent * ts, ss->watchdog_s);
                ss->safe = 1;
                send_safety_stop(ss, "watchdog", detail, ss->k + 1);
                ramp_step(ss, 1);
            } else if (apply(ss, ss->applied, 1)) {
                return -1;
            }
        } else {
            silent = 0;
            if (apply(ss, duty, 0)) return -1;
        }
        next_tick += ts;
        if (next_tick < now_s()) next_tick = now_s() + ts;
    }
}

static void run_session(const config *cfg, conn *c, int listener) {
    static json_doc doc;
    session ss;
    memset(&ss, 0, sizeof ss);
    ss.cfg = cfg;
    ss.c = c;
    plant_init(&ss.p, cfg->k, cfg->t1, cfg->t2, cfg->ts);
    ss.p.quantum_n = cfg->quantum_n;
    c->listener = -1;  /* handshakes are short (--handshake-timeout-s) and served one after another */
    if (handshake(&ss, &doc)) return;
    logf_("client %s controls the rig (%s)", c->peer, cfg->realtime ? "realtime" : "lockstep");
    c->listener = listener;  /* from now on, a second client gets `busy` at once */
    for (;;) {
        if (cfg->realtime && ss.started && !ss.safe) {
            int r = realtime_loop(&ss, &doc);
            if (r <= 0) break;
        }
        int r = recv_frame(c, now_s() + cfg->idle_timeout_s, &doc);
        if (r == R_TIMEOUT) {
            char msg[120];
            snprintf(msg, sizeof msg, "no command for %g s (idle timeout)", cfg->idle_timeout_s);
            if (ss.started && !ss.safe) enter_safe(&ss, "watchdog", msg, ss.k + 1, 1);
            snprintf(msg, sizeof msg, "no request within %g s", cfg->idle_timeout_s);
            send_error(c, "timeout", msg);
            break;
        }
        if (r != R_FRAME) { frame_error(&ss, r, &doc); break; }
        int got = 0;
        double duty = 0.0;
        int go = on_frame(&ss, &doc, &got, &duty);
        if (go <= 0) break;
        if (got && apply(&ss, duty, 0)) break;
    }
    if (ss.started && !ss.safe) enter_safe(&ss, "connection_lost", "the session ended without close", ss.k + 1, 0);
    plant_stop(&ss.p);
}

/* --- main --------------------------------------------------------------------------------- */

static int is_loopback(const char *host) {
    return strcmp(host, "localhost") == 0 || strncmp(host, "127.", 4) == 0 || strcmp(host, "::1") == 0;
}

static void usage(void) {
    fprintf(stderr,
            "usage: workbench-rig [--host 127.0.0.1|::1] [--port N] [--pace lockstep|realtime]\n"
            "  [--k N_PER_DUTY] [--t1 S] [--t2 S] [--ts S] [--noise-n N] [--quantum-n N]\n"
            "  [--force-max-n N] [--force-min-n N] [--pressure-max-pa PA] [--stroke-min-m M] [--stroke-max-m M]\n"
            "  [--watchdog-s S] [--idle-timeout-s S] [--handshake-timeout-s S] [--stop-ramp-per-s R]\n"
            "  [--max-connections N]\n");
}

int main(int argc, char **argv) {
    config cfg = {"127.0.0.1", 7600, 0, 11310.0, 0.13, 6.8, 0.01, 2.0, 0.5,
                  {INFINITY, -INFINITY, INFINITY, -INFINITY, INFINITY}, 0.05, 30.0, 2.0, 10.0, -1};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (i + 1 >= argc) { usage(); return 2; }
        const char *v = argv[++i];
        char *end = NULL;
        double d = strtod(v, &end);
        int numeric = end && *end == '\0' && end != v;
        if (strcmp(a, "--host") == 0) snprintf(cfg.host, sizeof cfg.host, "%s", v);
        else if (strcmp(a, "--pace") == 0) {
            if (strcmp(v, "realtime") == 0) cfg.realtime = 1;
            else if (strcmp(v, "lockstep") == 0) cfg.realtime = 0;
            else { usage(); return 2; }
        } else if (!numeric) { fprintf(stderr, "workbench-rig: %s %s: not a number\n", a, v); return 2; }
        else if (strcmp(a, "--port") == 0) cfg.port = (int)d;
        else if (strcmp(a, "--k") == 0) cfg.k = d;
        else if (strcmp(a, "--t1") == 0) cfg.t1 = d;
        else if (strcmp(a, "--t2") == 0) cfg.t2 = d;
        else if (strcmp(a, "--ts") == 0) cfg.ts = d;
        else if (strcmp(a, "--noise-n") == 0) cfg.noise_n = d;
        else if (strcmp(a, "--quantum-n") == 0) cfg.quantum_n = d;
        else if (strcmp(a, "--force-max-n") == 0) cfg.lim.force_max_n = d;
        else if (strcmp(a, "--force-min-n") == 0) cfg.lim.force_min_n = d;
        else if (strcmp(a, "--pressure-max-pa") == 0) cfg.lim.pressure_max_pa = d;
        else if (strcmp(a, "--stroke-min-m") == 0) cfg.lim.stroke_min_m = d;
        else if (strcmp(a, "--stroke-max-m") == 0) cfg.lim.stroke_max_m = d;
        else if (strcmp(a, "--watchdog-s") == 0) cfg.watchdog_s = d;
        else if (strcmp(a, "--idle-timeout-s") == 0) cfg.idle_timeout_s = d;
        else if (strcmp(a, "--handshake-timeout-s") == 0) cfg.handshake_timeout_s = d;
        else if (strcmp(a, "--stop-ramp-per-s") == 0) cfg.stop_ramp_per_s = d;
        else if (strcmp(a, "--max-connections") == 0) cfg.max_connections = (long)d;
        else { usage(); return 2; }
    }
    plant check;
    if (plant_init(&check, cfg.k, cfg.t1, cfg.t2, cfg.ts) || !(cfg.watchdog_s > 0) || !(cfg.idle_timeout_s > 0) ||
        !(cfg.handshake_timeout_s > 0) || !(cfg.stop_ramp_per_s > 0) || cfg.noise_n < 0 || cfg.quantum_n < 0) {
        fprintf(stderr, "workbench-rig: K, T1, T2, Ts, timeouts and the ramp rate must be > 0\n");
        return 2;
    }
    if (!is_loopback(cfg.host)) {
        fprintf(stderr, "workbench-rig: --host %s refused: this rig side has no authentication; bind 127.0.0.1 or "
                "::1 and reach it through an SSH tunnel\n", cfg.host);
        return 2;
    }
    signal(SIGPIPE, SIG_IGN);
    int v6 = strchr(cfg.host, ':') != NULL;
    int lfd = socket(v6 ? AF_INET6 : AF_INET, SOCK_STREAM, 0);
    if (lfd < 0) { perror("socket"); return 1; }
    int one = 1;
    setsockopt(lfd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    struct sockaddr_storage addr;
    socklen_t alen;
    memset(&addr, 0, sizeof addr);
    if (v6) {
        struct sockaddr_in6 *a6 = (struct sockaddr_in6 *)&addr;
        a6->sin6_family = AF_INET6;
        a6->sin6_port = htons((unsigned short)cfg.port);
        a6->sin6_addr = in6addr_loopback;
        alen = sizeof *a6;
    } else {
        struct sockaddr_in *a4 = (struct sockaddr_in *)&addr;
        a4->sin_family = AF_INET;
        a4->sin_port = htons((unsigned short)cfg.port);
        if (strcmp(cfg.host, "localhost") == 0) a4->sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        else if (inet_pton(AF_INET, cfg.host, &a4->sin_addr) != 1) { fprintf(stderr, "workbench-rig: bad host\n"); return 2; }
        alen = sizeof *a4;
    }
    if (bind(lfd, (struct sockaddr *)&addr, alen) || listen(lfd, 64)) {
        fprintf(stderr, "workbench-rig: cannot serve on %s:%d: %s\n", cfg.host, cfg.port, strerror(errno));
        return 1;
    }
    alen = sizeof addr;
    getsockname(lfd, (struct sockaddr *)&addr, &alen);
    int port = ntohs(v6 ? ((struct sockaddr_in6 *)&addr)->sin6_port : ((struct sockaddr_in *)&addr)->sin_port);
    printf(v6 ? "tcp://[%s]:%d\n" : "tcp://%s:%d\n", strcmp(cfg.host, "localhost") == 0 ? "127.0.0.1" : cfg.host, port);
    fflush(stdout);

    static conn c;
    for (long served = 0; cfg.max_connections < 0 || served < cfg.max_connections; served++) {
        struct sockaddr_storage peer;
        socklen_t plen = sizeof peer;
        int fd = accept(lfd, (struct sockaddr *)&peer, &plen);
        if (fd < 0) { if (errno == EINTR) { served--; continue; } perror("accept"); continue; }
        setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        memset(&c, 0, sizeof c);
        c.fd = fd;
        c.listener = -1;
        char ip[64] = "?";
        if (peer.ss_family == AF_INET6) inet_ntop(AF_INET6, &((struct sockaddr_in6 *)&peer)->sin6_addr, ip, sizeof ip);
        else inet_ntop(AF_INET, &((struct sockaddr_in *)&peer)->sin_addr, ip, sizeof ip);
        snprintf(c.peer, sizeof c.peer, "%s", ip);
        run_session(&cfg, &c, lfd);
        close(fd);
    }
    close(lfd);
    return 0;
}
