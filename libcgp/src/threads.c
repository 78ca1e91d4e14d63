/* Every parallel loop of libcgp goes through cgp_parallel_chunks (issue 16): the caller's parallel-for when one
 * is given, else libcgp's own threads (threaded builds, _OPENMP defined) or a plain loop on the calling thread.
 *
 * Why not OpenMP's parallel for: its closing barrier waits for every thread of the team, including one the OS
 * has not scheduled yet, and libgomp spins after the region (GOMP_SPINCOUNT). Here the calling thread always
 * works, helpers only claim chunks that nobody has started, and the caller waits only for chunks in progress;
 * helpers sleep on a condition variable (no spinning) between calls. No global state: a team belongs to one
 * handle, and the per-call threads belong to one call. */
#if defined(__linux__) && !defined(_GNU_SOURCE)
#define _GNU_SOURCE /* sched_getaffinity */
#endif
#include "internal.h"

#if defined(__linux__)
#include <sched.h>
#endif

#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#if !CGP_RUNTIME
#include <unistd.h>
#endif

#if (defined(__x86_64__) || defined(__i386__)) && (defined(__GNUC__) || defined(__clang__))
#include <cpuid.h>
unsigned cgp_cpu_simd(void) {
    unsigned a, b, c, d, out = 0;
    if (!__get_cpuid(1, &a, &b, &c, &d)) return 0;
    if (c & bit_F16C) out |= CGP_CPU_F16C;
    const unsigned fma = c & bit_FMA;
    if (!(c & bit_OSXSAVE) || !(c & bit_AVX)) return out;
    unsigned lo, hi;
    __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
    if ((lo & 6u) != 6u) return out; /* the OS saves XMM and YMM */
    if (fma) out |= CGP_CPU_FMA;
    if (__get_cpuid_max(0, NULL) < 7) return out;
    __cpuid_count(7, 0, a, b, c, d);
    if (b & bit_AVX2) out |= CGP_CPU_AVX2;
    if ((b & bit_AVX512F) && (lo & 0xe0u) == 0xe0u) out |= CGP_CPU_AVX512F; /* and the opmask, ZMM state */
    return out;
}
#else
unsigned cgp_cpu_simd(void) { return 0; }
#endif

#if defined(_OPENMP)
#define CGP_OWN_THREADS 1
#include <pthread.h>
#else
#define CGP_OWN_THREADS 0
#endif

int cgp_processor_count(void) {
#if CGP_RUNTIME
    /* the engine runtime has no threads and asks the OS nothing (WASI has no such call): one lane, unless the
     * caller passes threads = N for its own parallel-for (cgp_runtime.h) */
    return 1;
#else
#if defined(__linux__)
    /* the cores this process may run on (taskset, cgroups cpusets): one cheap system call, whereas
     * sysconf(_SC_NPROCESSORS_ONLN) reads a /sys file (~10 us, too slow for a per-frame path) */
    cpu_set_t set;
    if (sched_getaffinity(0, sizeof set, &set) == 0) {
        int c = CPU_COUNT(&set);
        if (c >= 1) return c;
    }
#endif
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n < 1 ? 1 : n > 1024 ? 1024 : (int)n;
#endif
}

int cgp_thread_count(int requested, size_t tasks) {
    /* also without threads of its own: workspaces (lanes) for a caller's parallel-for, serially just unused.
     * At most CGP_MAX_LANES: one workspace per requested thread, so an absurd count must not allocate for
     * minutes (threads = 100000 spent 40 s making workspaces before this cap). */
    int n = requested > 0 ? requested : cgp_processor_count();
    if (n > CGP_MAX_LANES) n = CGP_MAX_LANES;
    if (n < 1) n = 1;
    if (tasks < (size_t)n) n = tasks > 0 ? (int)tasks : 1;
    return n;
}

double cgp_seconds(void) {
#if CGP_RUNTIME
    return 0.0; /* the runtime reads no clock: its only timed path (one frame alone or with a team) has no team */
#else
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
#endif
}

/* One call's work: items [0, n) handed out `chunk` at a time from `next`. */
typedef struct chunk_job {
    atomic_size_t next;
    size_t n, chunk;
    int lanes;
    cgp_lane_fn fn;
    void *ctx;
} chunk_job;

/* Lane `lane` claims chunks until none is left. Which lane computes an item never changes its result (lanes
 * only own scratch), so the output is the same for any number of lanes and any executor. */
static void run_lane(chunk_job *job, int lane) {
    for (;;) {
        size_t b = atomic_fetch_add_explicit(&job->next, job->chunk, memory_order_relaxed);
        if (b >= job->n) return;
        size_t e = job->n - b < job->chunk ? job->n : b + job->chunk;
        job->fn(job->ctx, lane, b, e);
    }
}

/* The caller's parallel-for sees lanes as its items: body(ctx, begin, end) runs lanes [begin, end). */
static void lanes_body(void *ctx, size_t begin, size_t end) {
    chunk_job *job = ctx;
    for (size_t l = begin; l < end && l < (size_t)job->lanes; ++l) run_lane(job, (int)l);
}

#if CGP_OWN_THREADS
/* Caller's wait for helpers finishing their last chunk: ~20 us of pause instructions at most. */
#define TEAM_CALLER_SPIN 4000

static inline void cpu_relax(void) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

struct cgp_team {
    cgp_allocator alloc;
    int helpers, started;
    pthread_t *threads;
    pthread_mutex_t mu;
    pthread_cond_t wake; /* helpers wait here for a job */
    pthread_cond_t done; /* the caller waits here for helpers inside the job */
    unsigned long gen;   /* job number */
    int open;            /* helpers may still join the current job */
    int next_lane;       /* lane of the next helper to join */
    atomic_int active;   /* helpers inside the current job (changed under mu; read without it by the caller) */
    int quit;
    chunk_job *job;
    pid_t pid;           /* the process whose threads these are (see team_forked) */
};

/* A child of fork() has none of its parent's helper threads, and the team's mutex may have been held by one
 * of them at the fork: such a child must not touch the team's locks or join its threads (a join would wait
 * forever). There it runs every chunk on the caller and frees only the memory. */
static int team_forked(const cgp_team *t) { return getpid() != t->pid; }

static void *team_helper(void *arg) {
    cgp_team *t = arg;
    unsigned long seen = 0;
    pthread_mutex_lock(&t->mu);
    for (;;) {
        while (!t->quit && !(t->open && t->gen != seen)) pthread_cond_wait(&t->wake, &t->mu);
        if (t->quit) break;
        seen = t->gen;
        chunk_job *job = t->job;
        /* woken late: every chunk is taken already, so joining would only make the caller wait */
        if (t->next_lane >= job->lanes || atomic_load_explicit(&job->next, memory_order_relaxed) >= job->n) continue;
        int lane = t->next_lane++;
        atomic_fetch_add(&t->active, 1);
        pthread_mutex_unlock(&t->mu);
        run_lane(job, lane);
        pthread_mutex_lock(&t->mu);
        if (atomic_fetch_sub(&t->active, 1) == 1 && !t->open) pthread_cond_signal(&t->done);
    }
    pthread_mutex_unlock(&t->mu);
    return NULL;
}

cgp_team *cgp_team_create(const cgp_allocator *a, int helpers) {
    if (helpers < 1) return NULL;
    cgp_allocator al = cgp_allocator_or_default(a);
    cgp_team *t = cgp_alloc(&al, sizeof *t);
    if (!t) return NULL;
    memset(t, 0, sizeof *t);
    t->alloc = al;
    t->pid = getpid();
    t->threads = cgp_calloc_array(&al, (size_t)helpers, sizeof *t->threads);
    if (!t->threads || pthread_mutex_init(&t->mu, NULL) != 0) {
        cgp_free(&al, t->threads);
        cgp_free(&al, t);
        return NULL;
    }
    pthread_cond_init(&t->wake, NULL);
    pthread_cond_init(&t->done, NULL);
    atomic_init(&t->active, 0);
    for (int i = 0; i < helpers; ++i) {
        if (pthread_create(&t->threads[i], NULL, team_helper, t) != 0) break;
        ++t->started;
    }
    t->helpers = t->started;
    if (t->started == 0) {
        cgp_team_free(t);
        return NULL;
    }
    return t;
}

void cgp_team_free(cgp_team *t) {
    if (!t) return;
    if (team_forked(t)) { /* the parent's threads and locks are not this process's to join or destroy */
        cgp_allocator al = t->alloc;
        cgp_free(&al, t->threads);
        cgp_free(&al, t);
        return;
    }
    pthread_mutex_lock(&t->mu);
    t->quit = 1;
    pthread_cond_broadcast(&t->wake);
    pthread_mutex_unlock(&t->mu);
    for (int i = 0; i < t->started; ++i) pthread_join(t->threads[i], NULL);
    pthread_cond_destroy(&t->wake);
    pthread_cond_destroy(&t->done);
    pthread_mutex_destroy(&t->mu);
    cgp_allocator al = t->alloc;
    cgp_free(&al, t->threads);
    cgp_free(&al, t);
}

int cgp_team_size(const cgp_team *t) { return t ? t->helpers + 1 : 1; }

static void team_run(cgp_team *t, chunk_job *job) {
    if (team_forked(t)) {
        run_lane(job, 0);
        return;
    }
    pthread_mutex_lock(&t->mu);
    t->job = job;
    ++t->gen;
    t->open = 1;
    t->next_lane = 1;
    pthread_cond_broadcast(&t->wake);
    pthread_mutex_unlock(&t->mu);
    run_lane(job, 0);
    pthread_mutex_lock(&t->mu);
    t->open = 0; /* a helper that wakes from now on finds the job closed and sleeps again */
    pthread_mutex_unlock(&t->mu);
    /* Helpers still inside the job are running one chunk (a few microseconds): a bounded spin is cheaper than
     * sleeping and being woken; past it (the helper was preempted mid-chunk) sleep until it signals. */
    for (int spin = 0; spin < TEAM_CALLER_SPIN && atomic_load(&t->active) > 0; ++spin) cpu_relax();
    if (atomic_load(&t->active) > 0) {
        pthread_mutex_lock(&t->mu);
        while (atomic_load(&t->active) > 0) pthread_cond_wait(&t->done, &t->mu);
        pthread_mutex_unlock(&t->mu);
    }
}

typedef struct lane_arg {
    chunk_job *job;
    int lane;
} lane_arg;

static void *call_helper(void *arg) {
    lane_arg *la = arg;
    run_lane(la->job, la->lane);
    return NULL;
}

/* Threads for one call: lanes - 1 helpers beside the caller, joined before returning (nothing left running). */
static void call_threads_run(chunk_job *job) {
    enum { MAX_CALL_HELPERS = 63 };
    pthread_t th[MAX_CALL_HELPERS];
    lane_arg args[MAX_CALL_HELPERS];
    int started = 0;
    for (int l = 1; l < job->lanes && started < MAX_CALL_HELPERS; ++l) {
        args[started].job = job;
        args[started].lane = l;
        if (pthread_create(&th[started], NULL, call_helper, &args[started]) != 0) break; /* fewer lanes: same result */
        ++started;
    }
    run_lane(job, 0);
    for (int i = 0; i < started; ++i) pthread_join(th[i], NULL);
}
#else
cgp_team *cgp_team_create(const cgp_allocator *a, int helpers) { return NULL; }
void cgp_team_free(cgp_team *t) {}
int cgp_team_size(const cgp_team *t) { return 1; }
#endif

void cgp_parallel_chunks(const cgp_parallel_for *pf, cgp_team *team, int lanes, size_t n, size_t chunk,
                         cgp_lane_fn fn, void *ctx) {
    if (n == 0) return;
    if (chunk == 0) chunk = 1;
    if (lanes < 1) lanes = 1;
    chunk_job job;
    atomic_init(&job.next, 0);
    job.n = n;
    job.chunk = chunk;
    job.lanes = lanes;
    job.fn = fn;
    job.ctx = ctx;
    if (pf && pf->run && lanes > 1) {
        pf->run(pf->user, (size_t)lanes, 1, lanes_body, &job);
        run_lane(&job, 0); /* a parallel-for that skipped ranges leaves work: finish it here, same bits */
        return;
    }
    if (lanes == 1 || n <= chunk) {
        run_lane(&job, 0);
        return;
    }
#if CGP_OWN_THREADS
    if (team) {
        if (lanes > team->helpers + 1) job.lanes = team->helpers + 1;
        team_run(team, &job);
    } else {
        call_threads_run(&job);
    }
#else
    run_lane(&job, 0);
#endif
}

#if !CGP_RUNTIME
/* One frame alone or with the team, whichever has been faster lately: on a quiet machine the helper halves a
 * memory-bound frame; beside busy cores waking it costs more than it gives (its wake-up, or its preempting the
 * caller on the same core). Each frame's wall time updates its way's average, a sample counting at most 1.25x
 * the average (so preempted frames do not swing it: it tracks the typical frame, not the mean); every
 * CGP_FRAME_PROBE-th frame runs the other way to keep its average current.
 * The tail is tracked apart: a frame slower than CGP_FRAME_STALL x the typical alone frame is a stall (a helper
 * preempted inside its chunk makes the caller wait for the OS to run it again: a millisecond, against 0.1 ms).
 * Its rate per way is an average over the last ~32 frames of that way; while the team's exceeds
 * CGP_FRAME_STALL_MAX (1 in 128, so that its stalls stay out of the p99), frames run alone and the team is tried
 * only every CGP_FRAME_PROBE_SLOW-th frame (after one stall, 44 good probes to come back: (31/32)^44 / 32 <
 * 1/128). Measured on 2 cores beside one busy process (bench_contention): the editor's frame p99 was 5x the
 * quiet median with the team chosen by averages alone. tests/c/test_threads.c drives it with made-up timings. */
int cgp_frame_policy_choose(cgp_frame_policy *fp) {
    const int team_stalls = fp->stall_rate[1] > CGP_FRAME_STALL_MAX;
    int best = fp->avg_us[1] > 0 && fp->avg_us[0] > 0 ? fp->avg_us[1] < fp->avg_us[0] : fp->avg_us[1] == 0;
    if (team_stalls) best = 0;
    return ++fp->count % (team_stalls ? CGP_FRAME_PROBE_SLOW : CGP_FRAME_PROBE) == 0 ? !best : best;
}

void cgp_frame_policy_record(cgp_frame_policy *fp, int way, double us) {
    way = way != 0;
    if (!(us >= 0)) us = 0; /* a clock that went back (or NaN) counts as a fast frame, never as a stall */
    double *avg = &fp->avg_us[way];
    const double typical = fp->avg_us[0] > 0 ? fp->avg_us[0] : *avg;
    if (typical > 0)
        fp->stall_rate[way] += (1.0 / 32.0) * ((us > CGP_FRAME_STALL * typical) - fp->stall_rate[way]);
    if (*avg == 0) *avg = us;
    else *avg += 0.125 * ((us < 1.25 * *avg ? us : 1.25 * *avg) - *avg);
}
#endif
