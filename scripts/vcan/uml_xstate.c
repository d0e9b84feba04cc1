/* LD_PRELOAD shim for Debian's user-mode-linux 6.1 (linux.uml) on hosts whose XSAVE area is larger
 * than UML's register buffer (CPUs with AVX-512 / AMX).
 *
 * Why: UML keeps each guest thread's FPU state in a fixed buffer of sizeof(struct _xstate) = 832
 * bytes (x87, SSE, AVX) and moves it with ptrace(PTRACE_{GET,SET}REGSET, NT_X86_XSTATE). The host
 * kernel accepts a SETREGSET only with the whole XSAVE area of the host (on AVX-512 / AMX CPUs
 * several KiB) and answers EFAULT otherwise, so UML panics at its first user process ("ptrace set
 * fp regs failed, errno = 14").
 *
 * What: for every NT_X86_XSTATE GETREGSET / SETREGSET this shim uses a whole-size buffer of its
 * own, one per UML buffer address (UML passes the same per-thread buffer every time), so the
 * AVX-512 state of each guest thread survives its context switches; UML sees its first 832 bytes
 * as before. Every other ptrace request goes straight to glibc.
 *
 * Limitation: a guest signal handler's AVX-512 upper halves are not separated from the interrupted
 * code's (UML's signal frame holds the 832-byte part only).
 *
 * Build: cc -O2 -shared -fPIC -o uml_xstate.so uml_xstate.c -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <elf.h>
#include <errno.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/types.h>
#include <sys/uio.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif

#define PROBE_SIZE 65536   /* larger than any XSAVE area so far (AMX: about 11 KiB) */
#define SLOTS 4096         /* open-addressing table of per-buffer copies */

typedef long (*ptrace_fn)(int, pid_t, void *, void *);

struct slot {
    void *key;      /* UML's buffer address */
    uint8_t *full;  /* whole XSAVE area for that buffer */
};

static struct slot table[SLOTS];
static size_t full_size;        /* the host's NT_X86_XSTATE size, learnt at the first GETREGSET */
static uint8_t *template_area;  /* first whole area read: fills a buffer never read before */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

static ptrace_fn real_ptrace(void)
{
    static ptrace_fn fn;
    if (fn == NULL)
        fn = (ptrace_fn)dlsym(RTLD_NEXT, "ptrace");
    return fn;
}

/* The whole-size copy for UML buffer `key`, created on first use (NULL when out of memory or slots). */
static uint8_t *slot_for(void *key)
{
    size_t h = ((uintptr_t)key >> 4) % SLOTS;
    for (size_t i = 0; i < SLOTS; i++) {
        struct slot *s = &table[(h + i) % SLOTS];
        if (s->key == key)
            return s->full;
        if (s->key == NULL) {
            s->full = calloc(1, full_size);
            if (s->full == NULL)
                return NULL;
            if (template_area != NULL)
                memcpy(s->full, template_area, full_size);
            s->key = key;
            return s->full;
        }
    }
    return NULL;
}

static long xstate_get(ptrace_fn fn, pid_t pid, struct iovec *uml)
{
    if (full_size == 0) {  /* learn the host's size: the kernel trims iov_len to it */
        uint8_t *probe = calloc(1, PROBE_SIZE);
        struct iovec iov = {probe, PROBE_SIZE};
        if (probe == NULL)
            return fn(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, uml);
        long r = fn(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov);
        if (r < 0) {
            free(probe);
            return r;
        }
        full_size = iov.iov_len;
        template_area = probe;
    }
    uint8_t *full = slot_for(uml->iov_base);
    if (full == NULL)
        return fn(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, uml);
    struct iovec iov = {full, full_size};
    long r = fn(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov);
    if (r < 0)
        return r;
    size_t n = uml->iov_len < full_size ? uml->iov_len : full_size;
    memcpy(uml->iov_base, full, n);
    uml->iov_len = n;
    return r;
}

static long xstate_set(ptrace_fn fn, pid_t pid, struct iovec *uml)
{
    if (full_size == 0 || uml->iov_len >= full_size)
        return fn(PTRACE_SETREGSET, pid, (void *)NT_X86_XSTATE, uml);
    uint8_t *full = slot_for(uml->iov_base);
    if (full == NULL)
        return fn(PTRACE_SETREGSET, pid, (void *)NT_X86_XSTATE, uml);
    memcpy(full, uml->iov_base, uml->iov_len);  /* UML's part as UML has it, the rest kept */
    struct iovec iov = {full, full_size};
    return fn(PTRACE_SETREGSET, pid, (void *)NT_X86_XSTATE, &iov);
}

long ptrace(enum __ptrace_request request, ...)
{
    va_list ap;
    va_start(ap, request);
    pid_t pid = va_arg(ap, pid_t);
    void *addr = va_arg(ap, void *);
    void *data = va_arg(ap, void *);
    va_end(ap);
    ptrace_fn fn = real_ptrace();
    if (fn == NULL) {
        errno = ENOSYS;
        return -1;
    }
    if ((request == PTRACE_GETREGSET || request == PTRACE_SETREGSET)
            && (uintptr_t)addr == NT_X86_XSTATE && data != NULL) {
        pthread_mutex_lock(&lock);
        long r = request == PTRACE_GETREGSET ? xstate_get(fn, pid, data)
                                             : xstate_set(fn, pid, data);
        int saved = errno;
        pthread_mutex_unlock(&lock);
        errno = saved;
        return r;
    }
    return fn(request, pid, addr, data);
}
