/* turret-arc life lock for C and C++ drivers (docs/driver-contract.md, "The life lock").
 *
 * A driver that holds its role's slot of the life segment for its whole run is seen dead by the controller
 * about 0.1 ms after a kill -9 or a crash: the kernel releases a dead thread's robust mutexes first thing in
 * its exit, before it tears the address space down (a pidfd, the controller's fallback, turns readable only
 * after that, some milliseconds later for an mlocked process). Optional and recommended.
 *
 *     TurretLifeLock life;
 *     int err = turret_life_hold(&life, "", prefix, TURRET_LIFE_ROLE_PLANT);  // on the loop's thread
 *     if (err) fprintf(stderr, "life lock %s: %s\n", life.path, strerror(err));  // then go on without it
 *     ... the driver's loop ...
 *     turret_life_release(&life);                                              // only on an orderly end
 *
 * Header only, C11 or C++11 with POSIX.1-2008 (-std=gnu11, or -D_POSIX_C_SOURCE=200809L) and glibc's robust
 * process-shared mutexes; link with -pthread. The same protocol as the
 * Rust processes (rt/os/src/life.rs) and the Python kit; tests/drivers/layout.rs compiles this header, compares
 * the layout and the path with the Rust ones, and checks that a killed C holder is seen dead by the Rust
 * watcher and an orderly one released.
 */
#ifndef TURRET_LIFE_H
#define TURRET_LIFE_H

#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define TURRET_LIFE_MAGIC "TURRLIFE"
#define TURRET_LIFE_VERSION 1u
#define TURRET_LIFE_SEGMENT_BYTES 4096
#define TURRET_LIFE_ROLE_CONTROLLER 0
#define TURRET_LIFE_ROLE_PLANT 1
/* How long a busy slot is retried: the controller's watcher probes the plant slot for a moment at a time. */
#define TURRET_LIFE_PATIENCE_MS 200

typedef struct TurretLifeSlot {
    pthread_mutex_t mutex; /* process-shared, robust */
    int32_t holder_pid;    /* written after locking, 0 after an orderly release */
} TurretLifeSlot;

typedef struct TurretLifeSegment {
    char magic[8];            /* "TURRLIFE", no NUL */
    uint32_t version;         /* TURRET_LIFE_VERSION */
    uint32_t mutex_bytes;     /* sizeof(pthread_mutex_t) of the creator: another C library's layout is refused */
    TurretLifeSlot slots[2];  /* [controller, plant] */
    uint64_t releases;        /* orderly releases */
} TurretLifeSegment;

#ifdef __cplusplus
static_assert(sizeof(TurretLifeSegment) <= TURRET_LIFE_SEGMENT_BYTES, "the life segment is one page");
#else
_Static_assert(sizeof(TurretLifeSegment) <= TURRET_LIFE_SEGMENT_BYTES, "the life segment is one page");
#endif

typedef struct TurretLifeLock {
    TurretLifeSegment *seg; /* NULL when not held */
    int role;
    ino_t ino;              /* the file held: the path may name a newer one after the other side's end */
    char path[128];         /* the segment's path, also set when holding failed (for the message) */
} TurretLifeLock;

/* /dev/shm/turret-life.<readable>.<hash>: <readable> is the prefix's first 64 characters with every character
 * other than ASCII letters, digits, '-' and '_' as '_'; <hash> the FNV-1a 64 of root_dir, one NUL, prefix.
 * root_dir is the iceoryx2 root the run uses (rt.ipc_root_dir; "" by default). Returns snprintf's count. */
static inline int turret_life_segment_path(char *buf, size_t len, const char *root_dir, const char *prefix) {
    const uint64_t prime = 0x100000001b3ull;
    uint64_t h = 0xcbf29ce484222325ull;
    for (const unsigned char *c = (const unsigned char *)root_dir; *c; c++) h = (h ^ *c) * prime;
    h *= prime; /* the NUL byte between root and prefix: h ^ 0 == h */
    for (const unsigned char *c = (const unsigned char *)prefix; *c; c++) h = (h ^ *c) * prime;
    char readable[65];
    size_t n = 0;
    /* The Rust and Python sides count characters, not bytes: a non-ASCII character (one UTF-8 sequence) is
     * one '_'. Continuation bytes (10xxxxxx) start no character. */
    for (const unsigned char *c = (const unsigned char *)prefix; *c && n < 64; c++) {
        if ((*c & 0xC0) == 0x80) continue;
        int ok = (*c >= 'a' && *c <= 'z') || (*c >= 'A' && *c <= 'Z') || (*c >= '0' && *c <= '9') || *c == '-' ||
                 *c == '_';
        readable[n++] = ok ? (char)*c : '_';
    }
    readable[n] = '\0';
    return snprintf(buf, len, "/dev/shm/turret-life.%s.%016llx", readable, (unsigned long long)h);
}

/* Writes the segment whole under another name and links it into place (nobody sees it half made); EEXIST
 * (someone was first) is success. Returns 0 or an errno. */
static inline int turret_life_create_(const char *path) {
    char tmp[160];
    static unsigned serial;
    snprintf(tmp, sizeof tmp, "%s.tmp-%d-c%u", path, (int)getpid(), serial++);
    int fd = open(tmp, O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
    if (fd < 0) return errno;
    int err = 0;
    TurretLifeSegment *s = (TurretLifeSegment *)MAP_FAILED;
    if (ftruncate(fd, TURRET_LIFE_SEGMENT_BYTES) != 0) {
        err = errno;
    } else if ((s = (TurretLifeSegment *)mmap(NULL, TURRET_LIFE_SEGMENT_BYTES, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0)) == MAP_FAILED) {
        err = errno;
    } else {
        memcpy(s->magic, TURRET_LIFE_MAGIC, 8);
        s->version = TURRET_LIFE_VERSION;
        s->mutex_bytes = (uint32_t)sizeof(pthread_mutex_t);
        pthread_mutexattr_t attr;
        err = pthread_mutexattr_init(&attr);
        if (!err) err = pthread_mutexattr_setpshared(&attr, PTHREAD_PROCESS_SHARED);
        if (!err) err = pthread_mutexattr_setrobust(&attr, PTHREAD_MUTEX_ROBUST);
        for (int i = 0; i < 2 && !err; i++) err = pthread_mutex_init(&s->slots[i].mutex, &attr);
        pthread_mutexattr_destroy(&attr);
        munmap(s, TURRET_LIFE_SEGMENT_BYTES);
        if (!err && link(tmp, path) != 0 && errno != EEXIST) err = errno;
    }
    close(fd);
    unlink(tmp);
    return err;
}

/* Opens (creating if absent) and checks the segment; returns 0 and the mapping, or an errno (EPROTO: not a
 * life segment of this layout; EPERM: another user's). */
static inline int turret_life_open_(const char *path, TurretLifeSegment **out, ino_t *ino) {
    for (int attempt = 0; attempt < 4; attempt++) {
        int fd = open(path, O_RDWR | O_CLOEXEC);
        if (fd < 0 && errno == ENOENT) {
            int err = turret_life_create_(path);
            if (err) return err;
            continue;
        }
        if (fd < 0) return errno;
        struct stat st;
        int err = 0;
        if (fstat(fd, &st) != 0) {
            err = errno;
        } else if (st.st_uid != geteuid()) {
            err = EPERM;
        } else if (st.st_size != TURRET_LIFE_SEGMENT_BYTES) {
            err = EPROTO;
        }
        TurretLifeSegment *s = (TurretLifeSegment *)MAP_FAILED;
        if (!err) {
            s = (TurretLifeSegment *)mmap(NULL, TURRET_LIFE_SEGMENT_BYTES, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
            if (s == MAP_FAILED) err = errno;
        }
        close(fd);
        if (err) return err;
        if (memcmp(s->magic, TURRET_LIFE_MAGIC, 8) != 0 || s->version != TURRET_LIFE_VERSION ||
            s->mutex_bytes != sizeof(pthread_mutex_t)) {
            munmap(s, TURRET_LIFE_SEGMENT_BYTES);
            return EPROTO;
        }
        *out = s;
        *ino = st.st_ino;
        return 0;
    }
    return ENOENT; /* created and removed again four times in a row: someone churns this name */
}

/* Holds `role`'s slot (TURRET_LIFE_ROLE_PLANT for a driver) on the calling thread, which must run the loop
 * and live as long as the driver does: its end is what the controller sees. A dead holder's leftover is taken
 * over. Returns 0, or an errno (EBUSY: another live process holds the role, its pid in the slot). Never call
 * turret_life_release on an error exit: a held lock left by a dying process is how the controller knows. */
static inline int turret_life_hold(TurretLifeLock *lock, const char *root_dir, const char *prefix, int role) {
    lock->seg = NULL;
    lock->role = role;
    turret_life_segment_path(lock->path, sizeof lock->path, root_dir, prefix);
    if (role != TURRET_LIFE_ROLE_CONTROLLER && role != TURRET_LIFE_ROLE_PLANT) return EINVAL;
    struct timespec t0, now;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        TurretLifeSegment *s;
        ino_t ino;
        int err = turret_life_open_(lock->path, &s, &ino);
        if (err) return err;
        pthread_mutex_t *m = &s->slots[role].mutex;
        int r = pthread_mutex_trylock(m);
        if (r == EOWNERDEAD) {
            pthread_mutex_consistent(m);
            r = 0;
        }
        if (r == EBUSY) {
            munmap(s, TURRET_LIFE_SEGMENT_BYTES);
            clock_gettime(CLOCK_MONOTONIC, &now);
            long ms = (now.tv_sec - t0.tv_sec) * 1000 + (now.tv_nsec - t0.tv_nsec) / 1000000;
            if (ms >= TURRET_LIFE_PATIENCE_MS) return EBUSY;
            struct timespec one_ms = {0, 1000000};
            nanosleep(&one_ms, NULL);
            continue;
        }
        if (r != 0) {
            munmap(s, TURRET_LIFE_SEGMENT_BYTES);
            return r;
        }
        /* Removed by the other side's orderly end between our open and our lock: lock the file there is now. */
        struct stat st;
        if (stat(lock->path, &st) != 0 || st.st_ino != ino) {
            pthread_mutex_unlock(m);
            munmap(s, TURRET_LIFE_SEGMENT_BYTES);
            continue;
        }
        __atomic_store_n(&s->slots[role].holder_pid, (int32_t)getpid(), __ATOMIC_RELEASE);
        lock->seg = s;
        lock->ino = ino;
        return 0;
    }
}

/* The orderly end, on the thread that holds it: pid 0, unlock; the file is removed when the other role is
 * free too (nobody uses it then). */
static inline void turret_life_release(TurretLifeLock *lock) {
    TurretLifeSegment *s = lock->seg;
    if (!s) return;
    int role = lock->role, other = 1 - role;
    __atomic_store_n(&s->slots[role].holder_pid, 0, __ATOMIC_RELEASE);
    __atomic_fetch_add(&s->releases, 1, __ATOMIC_RELAXED);
    int r = pthread_mutex_trylock(&s->slots[other].mutex);
    if (r == EOWNERDEAD) {
        pthread_mutex_consistent(&s->slots[other].mutex);
        r = 0;
    }
    if (r == 0) {
        struct stat st;
        if (stat(lock->path, &st) == 0 && st.st_ino == lock->ino) unlink(lock->path);
        pthread_mutex_unlock(&s->slots[other].mutex);
    }
    pthread_mutex_unlock(&s->slots[role].mutex);
    munmap(s, TURRET_LIFE_SEGMENT_BYTES);
    lock->seg = NULL;
}

#endif /* TURRET_LIFE_H */
