/* See json.h. */
#include "json.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const unsigned char *p, *end;
    json_doc *doc;
} parser;

static int fail(parser *ps, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(ps->doc->error, sizeof ps->doc->error, fmt, ap);
    va_end(ap);
    return -1;
}

static int valid_utf8(const unsigned char *s, size_t n) {
    size_t i = 0;
    while (i < n) {
        unsigned c = s[i];
        size_t len;
        unsigned min;
        if (c < 0x80) { i++; continue; }
        if ((c & 0xE0) == 0xC0) { len = 2; min = 0x80; c &= 0x1F; }
        else if ((c & 0xF0) == 0xE0) { len = 3; min = 0x800; c &= 0x0F; }
        else if ((c & 0xF8) == 0xF0) { len = 4; min = 0x10000; c &= 0x07; }
        else return 0;
        if (i + len > n) return 0;
        for (size_t k = 1; k < len; k++) {
            if ((s[i + k] & 0xC0) != 0x80) return 0;
            c = (c << 6) | (s[i + k] & 0x3F);
        }
        if (c < min || c > 0x10FFFF || (c >= 0xD800 && c <= 0xDFFF)) return 0;
        i += len;
    }
    return 1;
}

static void skip_ws(parser *ps) {
    while (ps->p < ps->end && (*ps->p == ' ' || *ps->p == '\t' || *ps->p == '\n' || *ps->p == '\r')) ps->p++;
}

static int put_utf8(char *out, size_t *n, size_t cap, unsigned long cp) {
    unsigned char b[4];
    size_t len;
    if (cp < 0x80) { b[0] = (unsigned char)cp; len = 1; }
    else if (cp < 0x800) { b[0] = (unsigned char)(0xC0 | (cp >> 6)); b[1] = (unsigned char)(0x80 | (cp & 0x3F)); len = 2; }
    else if (cp < 0x10000) {
        b[0] = (unsigned char)(0xE0 | (cp >> 12)); b[1] = (unsigned char)(0x80 | ((cp >> 6) & 0x3F));
        b[2] = (unsigned char)(0x80 | (cp & 0x3F)); len = 3;
    } else {
        b[0] = (unsigned char)(0xF0 | (cp >> 18)); b[1] = (unsigned char)(0x80 | ((cp >> 12) & 0x3F));
        b[2] = (unsigned char)(0x80 | ((cp >> 6) & 0x3F)); b[3] = (unsigned char)(0x80 | (cp & 0x3F)); len = 4;
    }
    if (*n + len >= cap) return -1;
    memcpy(out + *n, b, len);
    *n += len;
    return 0;
}

static int hex4(parser *ps, unsigned long *out) {
    unsigned long v = 0;
    if (ps->end - ps->p < 4) return -1;
    for (int k = 0; k < 4; k++) {
        unsigned c = *ps->p++;
        v <<= 4;
        if (c >= '0' && c <= '9') v |= c - '0';
        else if (c >= 'a' && c <= 'f') v |= c - 'a' + 10;
        else if (c >= 'A' && c <= 'F') v |= c - 'A' + 10;
        else return -1;
    }
    *out = v;
    return 0;
}

/* A string at ps->p (which is '"') into out (cap bytes, NUL-terminated). */
static int parse_string(parser *ps, char *out, size_t cap) {
    size_t n = 0;
    ps->p++;
    while (ps->p < ps->end) {
        unsigned c = *ps->p++;
        if (c == '"') { out[n] = '\0'; return 0; }
        if (c < 0x20) return fail(ps, "control character in a string");
        if (c == '\\') {
            if (ps->p >= ps->end) break;
            unsigned e = *ps->p++;
            unsigned long cp;
            switch (e) {
            case '"': cp = '"'; break;
            case '\\': cp = '\\'; break;
            case '/': cp = '/'; break;
            case 'b': cp = '\b'; break;
            case 'f': cp = '\f'; break;
            case 'n': cp = '\n'; break;
            case 'r': cp = '\r'; break;
            case 't': cp = '\t'; break;
            case 'u':
                if (hex4(ps, &cp)) return fail(ps, "bad \\u escape");
                if (cp >= 0xD800 && cp <= 0xDBFF) {
                    unsigned long lo;
                    if (ps->end - ps->p < 6 || ps->p[0] != '\\' || ps->p[1] != 'u') return fail(ps, "lone surrogate");
                    ps->p += 2;
                    if (hex4(ps, &lo) || lo < 0xDC00 || lo > 0xDFFF) return fail(ps, "lone surrogate");
                    cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
                } else if (cp >= 0xDC00 && cp <= 0xDFFF) {
                    return fail(ps, "lone surrogate");
                }
                break;
            default:
                return fail(ps, "bad escape \\%c", (int)e);
            }
            if (put_utf8(out, &n, cap, cp)) return fail(ps, "string longer than %d bytes", (int)cap - 1);
            continue;
        }
        if (n + 1 >= cap) return fail(ps, "string longer than %d bytes", (int)cap - 1);
        out[n++] = (char)c;
    }
    return fail(ps, "unterminated string");
}

static int parse_number(parser *ps, json_node *node) {
    const unsigned char *start = ps->p;
    int is_int = 1, digits = 0;
    if (ps->p < ps->end && *ps->p == '-') ps->p++;
    if (ps->p >= ps->end) return fail(ps, "bad number");
    if (*ps->p == '0') { ps->p++; digits = 1; }
    else if (*ps->p >= '1' && *ps->p <= '9') { while (ps->p < ps->end && *ps->p >= '0' && *ps->p <= '9') { ps->p++; digits++; } }
    else return fail(ps, "bad number");
    if (ps->p < ps->end && *ps->p == '.') {
        is_int = 0;
        ps->p++;
        if (ps->p >= ps->end || *ps->p < '0' || *ps->p > '9') return fail(ps, "bad number");
        while (ps->p < ps->end && *ps->p >= '0' && *ps->p <= '9') ps->p++;
    }
    if (ps->p < ps->end && (*ps->p == 'e' || *ps->p == 'E')) {
        is_int = 0;
        ps->p++;
        if (ps->p < ps->end && (*ps->p == '+' || *ps->p == '-')) ps->p++;
        if (ps->p >= ps->end || *ps->p < '0' || *ps->p > '9') return fail(ps, "bad number");
        while (ps->p < ps->end && *ps->p >= '0' && *ps->p <= '9') ps->p++;
    }
    size_t len = (size_t)(ps->p - start);
    char tmp[400];
    if (len >= sizeof tmp) return fail(ps, "number of %zu characters", len);
    memcpy(tmp, start, len);
    tmp[len] = '\0';
    errno = 0;
    if (is_int) {
        if (digits > 19) return fail(ps, "integer of %d digits (at most 19)", digits);
        long long v = strtoll(tmp, NULL, 10);
        if (errno == ERANGE) return fail(ps, "integer out of range");
        node->type = J_INT;
        node->i = v;
        node->d = (double)v;
    } else {
        double v = strtod(tmp, NULL);
        if (!isfinite(v)) return fail(ps, "number overflows a double");
        node->type = J_NUM;
        node->d = v;
    }
    return 0;
}

static int new_node(parser *ps, int parent, const char *key) {
    json_doc *doc = ps->doc;
    if (doc->n >= JSON_MAX_NODES) return fail(ps, "more than %d values", JSON_MAX_NODES);
    json_node *node = &doc->nodes[doc->n];
    memset(node, 0, sizeof *node);
    node->parent = parent;
    if (key) snprintf(node->key, sizeof node->key, "%s", key);
    return doc->n++;
}

static int parse_value(parser *ps, int parent, const char *key, int depth);

static int parse_container(parser *ps, int idx, int depth, int is_obj) {
    json_doc *doc = ps->doc;
    char key[JSON_MAX_KEY];
    ps->p++;
    skip_ws(ps);
    if (ps->p < ps->end && *ps->p == (is_obj ? '}' : ']')) { ps->p++; return 0; }
    for (;;) {
        skip_ws(ps);
        if (is_obj) {
            if (ps->p >= ps->end || *ps->p != '"') return fail(ps, "expected a member name");
            if (parse_string(ps, key, sizeof key)) return -1;
            if (strlen(key) == 0) return fail(ps, "empty member name");
            for (int j = idx + 1; j < doc->n; j++)
                if (doc->nodes[j].parent == idx && strcmp(doc->nodes[j].key, key) == 0)
                    return fail(ps, "duplicate key '%.40s'", key);
            skip_ws(ps);
            if (ps->p >= ps->end || *ps->p != ':') return fail(ps, "expected ':'");
            ps->p++;
        }
        if (parse_value(ps, idx, is_obj ? key : NULL, depth + 1)) return -1;
        skip_ws(ps);
        if (ps->p >= ps->end) return fail(ps, "unterminated container");
        if (*ps->p == ',') { ps->p++; continue; }
        if (*ps->p == (is_obj ? '}' : ']')) { ps->p++; return 0; }
        return fail(ps, "expected ',' or a closing bracket");
    }
}

static int parse_value(parser *ps, int parent, const char *key, int depth) {
    skip_ws(ps);
    if (ps->p >= ps->end) return fail(ps, "value expected");
    int idx = new_node(ps, parent, key);
    if (idx < 0) return -1;
    json_node *node = &ps->doc->nodes[idx];
    unsigned c = *ps->p;
    if (c == '{' || c == '[') {
        if (depth >= JSON_MAX_DEPTH) return fail(ps, "nested deeper than %d levels", JSON_MAX_DEPTH);
        node->type = c == '{' ? J_OBJ : J_ARR;
        return parse_container(ps, idx, depth, c == '{');
    }
    if (c == '"') { node->type = J_STR; return parse_string(ps, node->str, sizeof node->str); }
    if (c == '-' || (c >= '0' && c <= '9')) return parse_number(ps, node);
    if (ps->end - ps->p >= 4 && memcmp(ps->p, "true", 4) == 0) { node->type = J_BOOL; node->i = 1; ps->p += 4; return 0; }
    if (ps->end - ps->p >= 5 && memcmp(ps->p, "false", 5) == 0) { node->type = J_BOOL; node->i = 0; ps->p += 5; return 0; }
    if (ps->end - ps->p >= 4 && memcmp(ps->p, "null", 4) == 0) { node->type = J_NULL; ps->p += 4; return 0; }
    return fail(ps, "unexpected character '%c'", (int)c);
}

int json_parse(json_doc *doc, const char *text, size_t len) {
    parser ps = {(const unsigned char *)text, (const unsigned char *)text + len, doc};
    doc->n = 0;
    doc->error[0] = '\0';
    if (!valid_utf8(ps.p, len)) return fail(&ps, "not UTF-8");
    skip_ws(&ps);
    if (ps.p >= ps.end || *ps.p != '{') return fail(&ps, "not a JSON object");
    if (parse_value(&ps, -1, NULL, 0)) return -1;
    skip_ws(&ps);
    if (ps.p != ps.end) return fail(&ps, "trailing bytes after the object");
    return 0;
}

int json_get(const json_doc *doc, int obj, const char *key) {
    for (int j = obj + 1; j < doc->n; j++)
        if (doc->nodes[j].parent == obj && strcmp(doc->nodes[j].key, key) == 0) return j;
    return -1;
}

int json_count(const json_doc *doc, int obj) {
    int n = 0;
    for (int j = obj + 1; j < doc->n; j++) n += doc->nodes[j].parent == obj;
    return n;
}

int json_child(const json_doc *doc, int obj, int i) {
    for (int j = obj + 1; j < doc->n; j++)
        if (doc->nodes[j].parent == obj && i-- == 0) return j;
    return -1;
}

/* --- writer ------------------------------------------------------------------------------- */

static void put(json_writer *w, const char *s, size_t n) {
    if (w->failed) return;
    if (w->len + n + 1 > w->cap) {
        size_t cap = w->cap ? w->cap : 256;
        while (cap < w->len + n + 1) cap *= 2;
        char *b = realloc(w->buf, cap);
        if (!b) { w->failed = 1; return; }
        w->buf = b;
        w->cap = cap;
    }
    memcpy(w->buf + w->len, s, n);
    w->len += n;
    w->buf[w->len] = '\0';
}

static void put_escaped(json_writer *w, const char *s) {
    put(w, "\"", 1);
    for (; *s; s++) {
        unsigned char c = (unsigned char)*s;
        char esc[8];
        if (c == '"' || c == '\\') { esc[0] = '\\'; esc[1] = (char)c; put(w, esc, 2); }
        else if (c < 0x20) { snprintf(esc, sizeof esc, "\\u%04x", c); put(w, esc, 6); }
        else put(w, (const char *)&c, 1);
    }
    put(w, "\"", 1);
}

static void member(json_writer *w, const char *key) {
    if (!w->first) put(w, ",", 1);
    w->first = 0;
    put_escaped(w, key);
    put(w, ":", 1);
}

void jw_begin(json_writer *w) { w->len = 0; w->failed = 0; w->first = 1; put(w, "{", 1); }
void jw_str(json_writer *w, const char *key, const char *value) { member(w, key); put_escaped(w, value); }
void jw_num(json_writer *w, const char *key, double value) {
    char tmp[40];
    member(w, key);
    if (!isfinite(value)) { put(w, "null", 4); return; }
    int n = snprintf(tmp, sizeof tmp, "%.17g", value);
    /* a JSON number needs no '.' but must not read back as an int of a different type: keep it a float */
    if (!strpbrk(tmp, ".eE") && n + 2 < (int)sizeof tmp) { tmp[n++] = '.'; tmp[n++] = '0'; tmp[n] = '\0'; }
    put(w, tmp, (size_t)n);
}
void jw_int(json_writer *w, const char *key, long long value) {
    char tmp[32];
    member(w, key);
    int n = snprintf(tmp, sizeof tmp, "%lld", value);
    put(w, tmp, (size_t)n);
}
void jw_bool(json_writer *w, const char *key, int value) { member(w, key); put(w, value ? "true" : "false", value ? 4 : 5); }
void jw_null(json_writer *w, const char *key) { member(w, key); put(w, "null", 4); }
void jw_open(json_writer *w, const char *key) { member(w, key); put(w, "{", 1); w->first = 1; }
void jw_close(json_writer *w) { put(w, "}", 1); w->first = 0; }
void jw_free(json_writer *w) { free(w->buf); w->buf = NULL; w->len = w->cap = 0; }
