/* The tests' C hosts' logger: every message on stderr as "[instance status category]
 * message" (the message is a format, as FMI 2.0 says). */
#ifndef FLEXARM_TEST_HOST_LOG_H
#define FLEXARM_TEST_HOST_LOG_H
#include <stdarg.h>
#include <stdio.h>

#include "fmi2Functions.h"

static void log_message(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}
#endif
