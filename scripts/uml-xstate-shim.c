/*
 * LD_PRELOAD shim for Debian's user-mode-linux kernel (linux.uml).
 *
 * Why: UML restores a guest task's FPU state with PTRACE_SETREGSET(NT_X86_XSTATE) using a buffer
 * of the size it was built for (2696 bytes: x87, SSE, AVX, AVX-512, PKRU). The host kernel only
 * accepts a buffer of exactly its own XSAVE size, which is larger on CPUs with AMX (11008 bytes),
 * so every guest process dies with "ptrace set fp regs failed, errno = 14". This shim pads such a
 * short buffer to the host's size. The padded part holds components UML never saves (AMX tiles,
 * which no guest process can enable); their bits are cleared in XSTATE_BV so the host loads them
 * in their initial state. Everything else is passed through unchanged.
 */
#define _GNU_SOURCE
#include <cpuid.h>
#include <dlfcn.h>
#include <elf.h>
#include <errno.h>
#include <stdarg.h>
#include <stdint.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/types.h>
#include <sys/uio.h>

#define XSAVE_MAX (64 * 1024)
#define XSTATE_BV_OFFSET 512

typedef long (*ptrace_fn)(int, pid_t, void *, void *);

/*
 * UML's host side is one thread: static state is enough (its kernel stacks are too small for the
 * buffer). CPUID is slow under virtualisation, so the component layout is read once per length.
 */
static unsigned char padded[XSAVE_MAX];
static size_t host_size;
static size_t kept_for_len;
static uint64_t kept_mask;

static ptrace_fn real_ptrace(void)
{
	static ptrace_fn fn;
	if (!fn)
		fn = (ptrace_fn)dlsym(RTLD_NEXT, "ptrace");
	return fn;
}

/* The host's XSAVE size for ptrace, asked once of the traced process itself. */
static size_t xsave_size(pid_t pid)
{
	if (!host_size) {
		struct iovec iov = {padded, sizeof(padded)};
		if (real_ptrace()(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &iov) == 0)
			host_size = iov.iov_len;
		memset(padded, 0, sizeof(padded));
	}
	return host_size;
}

/* XSTATE_BV bits of the components that lie wholly inside the first len bytes. */
static uint64_t components_within(size_t len)
{
	if (kept_for_len != len) {
		kept_mask = 0x3; /* x87 and SSE live in the legacy area */
		for (unsigned int i = 2; i < 64; i++) {
			unsigned int size, offset, ecx, edx;
			__cpuid_count(0xd, i, size, offset, ecx, edx);
			if (size && offset + size <= len)
				kept_mask |= 1ULL << i;
		}
		kept_for_len = len;
	}
	return kept_mask;
}

long ptrace(enum __ptrace_request request, ...)
{
	va_list ap;
	va_start(ap, request);
	pid_t pid = va_arg(ap, pid_t);
	void *addr = va_arg(ap, void *);
	void *data = va_arg(ap, void *);
	va_end(ap);

	if (request == PTRACE_SETREGSET && (long)addr == NT_X86_XSTATE && data) {
		struct iovec *iov = data;
		size_t full = xsave_size(pid);
		if (full > iov->iov_len && full <= sizeof(padded) && iov->iov_len > XSTATE_BV_OFFSET + 8) {
			uint64_t bv;
			/* Components past iov_len leave XSTATE_BV, so the host ignores what the tail holds. */
			memcpy(padded, iov->iov_base, iov->iov_len);
			memcpy(&bv, padded + XSTATE_BV_OFFSET, sizeof(bv));
			bv &= components_within(iov->iov_len);
			memcpy(padded + XSTATE_BV_OFFSET, &bv, sizeof(bv));
			struct iovec big = {padded, full};
			return real_ptrace()(request, pid, addr, &big);
		}
	}
	return real_ptrace()(request, pid, addr, data);
}
