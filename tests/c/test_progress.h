/* A cgp_progress_fn for the tests of the progress producers: counts the calls, checks that the fractions rise
 * and stay in (0, 1], and asks to stop on call `stop_at` (-1: never). */
#ifndef CGP_TEST_PROGRESS_H
#define CGP_TEST_PROGRESS_H

typedef struct progress_log {
    int calls, stop_at;
    double last;
    int increasing; /* 1 while every fraction was > the previous one and in (0, 1] */
} progress_log;

static progress_log progress_log_make(int stop_at) {
    progress_log p = {0, stop_at, 0.0, 1};
    return p;
}

static int progress_log_call(void *user, double fraction) {
    progress_log *p = user;
    if (!(fraction > p->last && fraction <= 1.0)) p->increasing = 0;
    p->last = fraction;
    return ++p->calls == p->stop_at;
}

#endif
