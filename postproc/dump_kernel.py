"""A small compiled kernel that parses a text dump's atom block into float64 columns.

Why a kernel: the goal is twice OVITO's text throughput (bench/README.md), and OVITO parses with
C++ on every core. The libraries measured here top out below that on one 60 000-atom
frame (polars ~280 MB/s per thread, pyarrow ~180, pandas ~190, numpy 100–110; see
``postproc/dump.py``), and part of their time goes to building a DataFrame we then take
apart. The kernel does only what a dump needs: split on runs of whitespace, check that
every line holds exactly ``ncol`` values, and write each value straight into its column
(column-major, so no transpose). Numbers are converted exactly: a decimal with at most
19 significant digits whose value m·10^e has m ≤ 2^53 and |e| ≤ 22 is m × 10^e or
m / 10^−e in one correctly rounded operation (Clinger's fast path: both factors are exact
doubles) — every ``%g`` and ``%.15e`` value LAMMPS and LIGGGHTS print; any other decimal
goes to the C library's ``strtod`` (correctly rounded in glibc), as do ``inf``/``nan``
spelt as Python's ``float`` accepts them. Hex floats and anything else are refused, like
``float()``/``np.loadtxt`` do. The block is split at newlines into one piece per core and
the pieces are parsed in threads (ctypes releases the GIL).

The C source below is compiled once with the system C compiler (``cc -O2``) into the
user's cache directory (``$XDG_CACHE_HOME/granflow``, keyed by the source's hash) and
loaded with ctypes. Without a compiler :func:`kernel` returns None and the reader uses
polars (then pyarrow, then numpy).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

C_SOURCE = r"""
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static const double P10[23] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10,
    1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* ' ', \t, \r, \v, \f: the whitespace str.split() and np.loadtxt skip (not \n). */
static inline int is_ws(char c) {
    return c == ' ' || ((unsigned char)(c - 9) <= 4u && c != '\n');
}
static inline int is_digit(char c) { return (unsigned)(c - '0') < 10u; }

static int lower_eq(const char *p, const char *end, const char *word) {
    size_t n = strlen(word);
    if ((size_t)(end - p) != n) return 0;
    for (size_t i = 0; i < n; i++) {
        char c = p[i];
        if (c >= 'A' && c <= 'Z') c = (char)(c - 'A' + 'a');
        if (c != word[i]) return 0;
    }
    return 1;
}

static inline int is_end(const char *p, const char *end) {
    return p >= end || *p == '\n' || is_ws(*p);
}

/* Parse the number starting at p; the pointer past it, or NULL if the token there is
   not a number. */
static inline const char *parse_number(const char *p, const char *end, double *out) {
    const char *s = p;
    int neg = 0;
    if (*p == '-') { neg = 1; p++; } else if (*p == '+') p++;
    uint64_t m = 0;
    const char *d0 = p;
    while (is_digit(*p)) { m = m * 10 + (uint64_t)(*p - '0'); p++; }
    int64_t nd = p - d0, exp10 = 0;
    if (*p == '.') {
        p++;
        const char *f0 = p;
        while (is_digit(*p)) { m = m * 10 + (uint64_t)(*p - '0'); p++; }
        exp10 = -(p - f0);
        nd += p - f0;
    }
    if (nd == 0) {  /* inf, infinity, nan (as float() spells them), else not a number */
        const char *t = p;
        while (!is_end(t, end)) t++;
        if (lower_eq(p, t, "inf") || lower_eq(p, t, "infinity")) {
            *out = neg ? -__builtin_inf() : __builtin_inf(); return t;
        }
        if (lower_eq(p, t, "nan")) { *out = __builtin_nan(""); return t; }
        return NULL;
    }
    if (*p == 'e' || *p == 'E') {
        p++;
        int eneg = 0;
        int64_t e = 0;
        if (*p == '+' || *p == '-') { eneg = (*p == '-'); p++; }
        const char *e0 = p;
        while (is_digit(*p)) { if (e < 100000) e = e * 10 + (*p - '0'); p++; }
        if (p == e0) return NULL;
        exp10 += eneg ? -e : e;
    }
    if (!is_end(p, end)) return NULL;
    if (nd <= 19 && m <= (1ull << 53) && exp10 >= -22 && exp10 <= 22) {
        double v = (double)m;  /* exact: m <= 2^53, and 10^|e| <= 10^22 is an exact double */
        v = exp10 < 0 ? v / P10[-exp10] : v * P10[exp10];
        *out = neg ? -v : v;
        return p;
    }
    char small[128];  /* more digits or a larger exponent: the C library, correctly rounded */
    size_t n = (size_t)(p - s);
    char *tmp = n < sizeof small ? small : (char *)malloc(n + 1);
    if (!tmp) return NULL;
    memcpy(tmp, s, n);
    tmp[n] = 0;
    char *stop;
    *out = strtod(tmp, &stop);
    int ok = stop == tmp + n;
    if (tmp != small) free(tmp);
    return ok ? p : NULL;
}

/* Number of newlines in buf[0:len). */
int64_t count_lines(const char *buf, int64_t len) {
    int64_t n = 0;
    const char *p = buf, *end = buf + len;
    while (p < end && (p = memchr(p, '\n', (size_t)(end - p)))) { n++; p++; }
    return n;
}

/* Parse nrows lines of ncol values from buf[0:len) into out[col * stride + row0 + i].
   Returns nrows on success, else -(i + 1) for the first bad line i (wrong value count,
   a value that is not a number, or a missing newline). */
int64_t parse_block(const char *buf, int64_t len, int64_t nrows, int32_t ncol,
                    double *out, int64_t row0, int64_t stride) {
    const char *p = buf, *end = buf + len;
    if (len <= 0 || buf[len - 1] != '\n') return -1;  /* the scans below stop at a '\n' */
    for (int64_t i = 0; i < nrows; i++) {
        double *o = out + row0 + i;
        if (p >= end) return -(i + 1);
        for (int32_t c = 0; c < ncol; c++, o += stride) {
            while (is_ws(*p)) p++;
            if (p >= end || *p == '\n') return -(i + 1);
            p = parse_number(p, end, o);
            if (!p) return -(i + 1);
        }
        while (is_ws(*p)) p++;
        if (p >= end || *p != '\n') return -(i + 1);
        p++;
    }
    return p == end ? nrows : -(nrows + 1);
}
"""

_LOCK = threading.Lock()
_LIB: ctypes.CDLL | None | bool = False  # False: not tried yet
_POOL: ThreadPoolExecutor | None = None


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "granflow"


def _build() -> ctypes.CDLL | None:
    digest = hashlib.sha256(C_SOURCE.encode()).hexdigest()[:16]
    lib = _cache_dir() / f"dump_kernel-{digest}.so"
    if not lib.is_file():
        cc = os.environ.get("CC", "cc")
        try:
            lib.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
                src, out = Path(tmp) / "k.c", Path(tmp) / "k.so"
                src.write_text(C_SOURCE)
                subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(out), str(src)],
                               check=True, capture_output=True, timeout=120)
                os.replace(out, lib)  # atomic: a concurrent build loses nothing
        except (OSError, subprocess.SubprocessError):
            return None
    try:
        cdll = ctypes.CDLL(str(lib))
    except OSError:
        return None
    fn = cdll.parse_block
    fn.restype = ctypes.c_int64
    fn.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_int32,
                   ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64]
    cdll.count_lines.restype = ctypes.c_int64
    cdll.count_lines.argtypes = [ctypes.c_void_p, ctypes.c_int64]
    return cdll


def kernel() -> ctypes.CDLL | None:
    """The compiled kernel, built on first use; None where no C compiler works."""
    global _LIB
    if _LIB is False:
        with _LOCK:
            if _LIB is False:
                _LIB = _build()
    return _LIB or None


def threads() -> int:
    """Threads per block: ``GRANFLOW_DUMP_THREADS``, else the CPU count."""
    try:
        return max(1, int(os.environ.get("GRANFLOW_DUMP_THREADS", "") or os.cpu_count() or 1))
    except ValueError:
        return 1


def _address(buf: bytes | bytearray) -> tuple[int, object]:
    """The address of ``buf``'s bytes and the object keeping the export alive."""
    if isinstance(buf, bytearray):
        keep = (ctypes.c_char * len(buf)).from_buffer(buf)
        return ctypes.addressof(keep), keep
    return ctypes.cast(ctypes.c_char_p(buf), ctypes.c_void_p).value, buf


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        with _LOCK:
            if _POOL is None:
                _POOL = ThreadPoolExecutor(threads(), thread_name_prefix="dump-parse")
    return _POOL


def fits(nbytes: int, natoms: int, ncol: int) -> bool:
    """Whether ``nbytes`` can hold ``natoms`` lines of ``ncol`` values: each takes at
    least ``2 * ncol`` bytes (a digit and a space or newline per value). Checked before
    the output is allocated, so a lying atom count costs no memory."""
    return natoms * 2 * ncol <= nbytes


def parse(buf: bytes | bytearray, natoms: int, ncol: int, start: int = 0,
          end: int | None = None) -> np.ndarray | None:
    """``(ncol, natoms)`` float64 values of the ``natoms`` lines of ``ncol`` values in
    ``buf[start:end]`` (read in place), or None when they are not exactly that (the
    caller then finds the bad line)."""
    lib = kernel()
    end = len(buf) if end is None else end
    if lib is None or natoms <= 0 or ncol <= 0 or not fits(end - start, natoms, ncol):
        return None
    out = np.empty((ncol, natoms), dtype=np.float64)  # bounded by the bytes: see fits()
    nthr = min(threads(), max(1, (end - start) // (1 << 20)))  # >= 1 MB per thread
    cuts = [start]
    for k in range(1, nthr):  # split at the newline after each k/nthr of the bytes
        at = buf.find(b"\n", start + (end - start) * k // nthr, end)
        if at < 0 or at + 1 <= cuts[-1] or at + 1 >= end:
            break
        cuts.append(at + 1)
    cuts.append(end)
    base, keep = _address(buf)
    spans = list(zip(cuts, cuts[1:]))
    ptr = out.ctypes.data
    try:
        if len(spans) == 1:
            rows = [natoms]
        else:
            rows = list(_pool().map(lambda ab: lib.count_lines(base + ab[0], ab[1] - ab[0]), spans))
            if sum(rows) != natoms:
                return None
        firsts = np.concatenate([[0], np.cumsum(rows)[:-1]]).tolist()

        def one(j: int) -> bool:
            a, b = spans[j]
            return lib.parse_block(base + a, b - a, rows[j], ncol, ptr, firsts[j], natoms) == rows[j]

        ok = [one(0)] if len(spans) == 1 else list(_pool().map(one, range(len(spans))))
    finally:
        del keep  # release the bytearray's export
    return out if all(ok) else None
