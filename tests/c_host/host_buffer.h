/* What both C hosts of the tests (fmi2_host.c, fmi3_host.c) do alike: numbers as the
 * scripts write them, and the commands on the serialized-state buffer, which call no
 * FMI function (tests/fmi_states.py is their Python twin):
 *   mangle flip|truncate|empty|garbage|grow      damage the buffer
 *   mangle forge_f64|forge_i32 OFFSET X          write X (float64 | int32) at byte OFFSET
 *                                                and fix the trailing FNV-1a checksum
 *   save PATH | load PATH                        write the buffer to a file / read it */
#ifndef FLEXARM_TEST_HOST_BUFFER_H
#define FLEXARM_TEST_HOST_BUFFER_H
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* a script's number; nan, inf, -inf as such */
static double num(const char *s) {
    if (!strcmp(s, "nan")) return NAN;
    if (!strcmp(s, "inf")) return INFINITY;
    if (!strcmp(s, "-inf")) return -INFINITY;
    return strtod(s, NULL);
}

/* the serialized state a script holds */
typedef struct { char *data; size_t n; } Buffer;

static int is_buffer_command(const char *cmd) {
    return !strcmp(cmd, "mangle") || !strcmp(cmd, "save") || !strcmp(cmd, "load");
}

/* mangle, save or load (is_buffer_command) with the script's words argv2[0..n-1]; the
 * status the script prints: 0, or 3 when a file cannot be written or read */
static int buffer_command(Buffer *b, int n, char **argv2) {
    const char *cmd = argv2[0];
    if (!strcmp(cmd, "mangle")) {
        const char *how = n > 1 ? argv2[1] : "";
        if (!strcmp(how, "flip") && b->n) b->data[b->n / 2] ^= 0x01;
        else if (!strcmp(how, "truncate")) b->n /= 2;
        else if (!strcmp(how, "empty")) b->n = 0;
        else if (!strcmp(how, "grow")) {
            b->data = realloc(b->data, b->n + 8);
            memset(b->data + b->n, 0, 8);
            b->n += 8;
        } else if ((!strcmp(how, "forge_f64") || !strcmp(how, "forge_i32")) && n > 3
                   && b->n >= 8) {
            size_t off = (size_t)strtoul(argv2[2], NULL, 10);
            if (how[6] == 'f' && off + 8 <= b->n - 8) {
                double x = num(argv2[3]);
                memcpy(b->data + off, &x, 8);
            } else if (how[6] == 'i' && off + 4 <= b->n - 8) {
                int x = atoi(argv2[3]);
                memcpy(b->data + off, &x, 4);
            }
            unsigned long long h = 0xcbf29ce484222325ULL;
            for (size_t k = 0; k < b->n - 8; k++) {
                h ^= (unsigned char)b->data[k];
                h *= 0x100000001b3ULL;
            }
            memcpy(b->data + b->n - 8, &h, 8);
        } else if (!strcmp(how, "garbage")) {
            free(b->data);
            b->n = 4096;
            b->data = malloc(b->n);
            for (size_t k = 0; k < b->n; k++) b->data[k] = (char)(k * 2654435761u >> 13);
        }
        return 0;
    }
    FILE *f = n > 1 ? fopen(argv2[1], cmd[0] == 's' ? "wb" : "rb") : NULL;
    int s = f ? 0 : 3;
    if (f && cmd[0] == 's') {
        fwrite(b->data, 1, b->n, f);
    } else if (f) {
        fseek(f, 0, SEEK_END);
        b->n = (size_t)ftell(f);
        fseek(f, 0, SEEK_SET);
        free(b->data);
        b->data = malloc(b->n ? b->n : 1);
        if (fread(b->data, 1, b->n, f) != b->n) s = 3;
    }
    if (f) fclose(f);
    return s;
}
#endif
