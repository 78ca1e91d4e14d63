/* Minimal test harness for the C tests: each test_*.c is one ctest executable.
 *   TEST(name) { ... CHECK(cond); CHECK_NEAR(a, b, tol); CHECK_STATUS(call, CGP_ERR_...); }
 *   int main(void) { RUN(name); ...; return test_summary(); }
 */
#ifndef CGP_TEST_MACROS_H
#define CGP_TEST_MACROS_H

#include <math.h>
#include <stdio.h>
#include <string.h>

static int test_failures_ = 0, test_checks_ = 0, tests_run_ = 0, tests_failed_ = 0;

#define TEST(name) static void name(void)

#define CHECK(cond)                                                                                      \
    do {                                                                                                 \
        ++test_checks_;                                                                                  \
        if (!(cond)) {                                                                                   \
            ++test_failures_;                                                                            \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);                     \
        }                                                                                                \
    } while (0)

/* |a - b| <= tol * max(1, |b|): relative for large values, absolute near zero. */
#define CHECK_NEAR(a, b, tol)                                                                            \
    do {                                                                                                 \
        double ca_ = (double)(a), cb_ = (double)(b), ct_ = (double)(tol);                                \
        ++test_checks_;                                                                                  \
        if (!(fabs(ca_ - cb_) <= ct_ * fmax(1.0, fabs(cb_)))) {                                          \
            ++test_failures_;                                                                            \
            fprintf(stderr, "%s:%d: CHECK_NEAR failed: %s = %.17g, %s = %.17g (tol %g)\n", __FILE__,     \
                    __LINE__, #a, ca_, #b, cb_, ct_);                                                    \
        }                                                                                                \
    } while (0)

/* The call returns `expected`; when it is an error, the cgp_error `e` must carry it and a message. */
#define CHECK_STATUS(call, expected, e)                                                                  \
    do {                                                                                                 \
        (e).status = CGP_OK; (e).msg[0] = '\0';                                                          \
        cgp_status cs_ = (call);                                                                         \
        ++test_checks_;                                                                                  \
        if (cs_ != (expected)) {                                                                         \
            ++test_failures_;                                                                            \
            fprintf(stderr, "%s:%d: %s returned %d (%s: %s), expected %d\n", __FILE__, __LINE__, #call,  \
                    (int)cs_, cgp_status_string(cs_), (e).msg, (int)(expected));                         \
        } else if ((expected) != CGP_OK && ((e).status != (expected) || (e).msg[0] == '\0')) {           \
            ++test_failures_;                                                                            \
            fprintf(stderr, "%s:%d: %s: cgp_error not filled (status %d, msg '%s')\n", __FILE__,         \
                    __LINE__, #call, (int)(e).status, (e).msg);                                          \
        }                                                                                                \
    } while (0)

#define RUN(name)                                                                                        \
    do {                                                                                                 \
        int before_ = test_failures_;                                                                    \
        ++tests_run_;                                                                                    \
        name();                                                                                          \
        if (test_failures_ != before_) {                                                                 \
            ++tests_failed_;                                                                             \
            fprintf(stderr, "FAIL %s\n", #name);                                                         \
        } else {                                                                                         \
            printf("ok   %s\n", #name);                                                                  \
        }                                                                                                \
    } while (0)

static inline int test_summary(void) {
    printf("%d tests, %d checks, %d failed checks, %d failed tests\n", tests_run_, test_checks_,
           test_failures_, tests_failed_);
    return test_failures_ == 0 ? 0 : 1;
}

#include "splitmix.h" /* the PRNG of the tests' and benchmarks' data */
static inline double test_uniform(unsigned long long *state) { return splitmix_uniform(state); }
static inline double test_normal(unsigned long long *state) { return splitmix_normal(state); }

#endif
