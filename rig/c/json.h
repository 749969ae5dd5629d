/* A small strict JSON reader and writer for the workbench rig protocol's frames.
 *
 * Reader: one object per frame; strings, numbers, true/false/null and nested objects/arrays up to
 * JSON_MAX_DEPTH levels. Refused (json_parse returns -1 with a message): invalid UTF-8, control
 * characters in strings, NaN/Infinity, numbers that overflow a double, integers of more than 19
 * digits, duplicate keys, deeper nesting, more than JSON_MAX_NODES values, trailing bytes.
 * Writer: a growing buffer of one object; doubles with 17 significant digits (round-trip exact),
 * non-finite doubles as null. C99, libc only.
 */
#ifndef WB_JSON_H
#define WB_JSON_H

#include <stddef.h>

#define JSON_MAX_DEPTH 3
#define JSON_MAX_NODES 256
#define JSON_MAX_KEY 64
#define JSON_MAX_STR 512

typedef enum { J_NULL, J_BOOL, J_INT, J_NUM, J_STR, J_OBJ, J_ARR } json_type;

typedef struct {
    json_type type;
    int parent;            /* index of the containing object/array, -1 for the root */
    char key[JSON_MAX_KEY];/* member name when the parent is an object */
    char str[JSON_MAX_STR];/* J_STR value */
    long long i;           /* J_INT value (also J_BOOL: 0/1) */
    double d;              /* J_NUM and J_INT value as a double */
} json_node;

typedef struct {
    json_node nodes[JSON_MAX_NODES];
    int n;
    char error[160];
} json_doc;

/* Parse len bytes; 0 on success (nodes[0] is the root object), -1 on refusal (doc->error says why). */
int json_parse(json_doc *doc, const char *text, size_t len);
/* Index of member `key` of object node `obj`, or -1. */
int json_get(const json_doc *doc, int obj, const char *key);
/* Number of members of node `obj`. */
int json_count(const json_doc *doc, int obj);
/* The i-th member (0-based) of node `obj`, or -1. */
int json_child(const json_doc *doc, int obj, int i);

typedef struct {
    char *buf;
    size_t len, cap;
    int first;  /* no member written yet */
    int failed; /* out of memory */
} json_writer;

void jw_begin(json_writer *w);          /* starts "{" */
void jw_str(json_writer *w, const char *key, const char *value);
void jw_num(json_writer *w, const char *key, double value);
void jw_int(json_writer *w, const char *key, long long value);
void jw_bool(json_writer *w, const char *key, int value);
void jw_null(json_writer *w, const char *key);
void jw_open(json_writer *w, const char *key);  /* nested object: "key":{ */
void jw_close(json_writer *w);                  /* } */
void jw_free(json_writer *w);

#endif
