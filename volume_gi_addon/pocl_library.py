"""PoCL's built-in function library, made to match the CPU its kernels are compiled for
(docs/design.md, "PoCL's built-in library").

PoCL 3.0's binary wheel picks its built-in library (``kernel-<triple>-<variant>.bc``) from the
CPU's feature flags, but compiles kernels for the CPU as its LLVM 14 names it. On a CPU with
AVX-512 that LLVM 14 does not know (AMD Zen 4 is named ``znver3``, which has none) the
AVX-512 library's functions need features the kernel lacks, so LLVM inlines none of them:
every ``fmin``, ``clamp`` or ``sqrt`` stays a call, nothing is vectorised, and every bake runs
15 to 40 times slower. ``repair`` then puts the AVX (F16C) variant in the AVX-512 library's
place for good, the original kept beside it, when the kernels' CPU has that variant's
features (every LLVM 14 name from Ivy Bridge on); for a CPU LLVM 14 does not know at all
('generic') no library of the wheel matches, and every bake warns.
"""

import os
import re
import tempfile
from importlib.util import find_spec
from pathlib import Path

# LLVM 14's x86 CPU names with AVX-512, for which PoCL's AVX-512 library inlines.
AVX512_CPUS = frozenset({
    'knl', 'knm', 'skylake-avx512', 'skx', 'cascadelake', 'cooperlake', 'cannonlake',
    'icelake-client', 'icelake-server', 'tigerlake', 'rocketlake', 'sapphirerapids',
    'x86-64-v4'})
REPLACEMENT = 'avx_f16c'  # Ivy Bridge's features: in every AVX-512 CPU's set
# LLVM 14's names with Ivy Bridge's features but no AVX-512: kernels compiled for one of them
# inline the REPLACEMENT library. 'generic' (a CPU LLVM 14 does not know) has no AVX at all:
# no library of the wheel matches it, so nothing is swapped and every bake warns.
F16C_CPUS = frozenset({
    'ivybridge', 'core-avx-i', 'haswell', 'core-avx2', 'broadwell', 'skylake', 'alderlake',
    'bdver2', 'bdver3', 'bdver4', 'znver1', 'znver2', 'znver3', 'x86-64-v3'})
KEPT_SUFFIX = '.volume-gi-original'


def compiled_for(version):
    """(target triple, LLVM CPU name) PoCL compiles a device's kernels for, from its version
    string ('OpenCL 3.0 PoCL HSTR: pthread-x86_64-unknown-linux-gnu-znver3'), or (None, None)
    when the device is not PoCL's x86-64 CPU device."""
    match = re.search(r'HSTR: [^-\s]+-(x86_64-[^-\s]+-[^-\s]+-[^-\s]+)-(\S+)$', version)
    return match.groups() if match else (None, None)


def host_flags(cpuinfo='/proc/cpuinfo'):
    """The CPU's feature flags, as Linux lists them (empty where it does not)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return frozenset()
    match = re.search(r'^flags\s*:(.*)$', text, re.M)
    return frozenset(match.group(1).split()) if match else frozenset()


def mismatched(cpu, flags):
    """Would PoCL link its AVX-512 library (the CPU has avx512f) into kernels compiled for
    ``cpu``, an LLVM CPU without AVX-512?"""
    return cpu is not None and 'avx512f' in flags and cpu not in AVX512_CPUS


def library_dir():
    """The folder of PoCL's built-in libraries in the installed pocl-binary-distribution,
    or None."""
    spec = find_spec('pocl_binary_distribution')
    if spec is None or not spec.submodule_search_locations:
        return None
    folder = Path(list(spec.submodule_search_locations)[0]) / '.libs' / 'share' / 'pocl'
    return folder if folder.is_dir() else None


def swap_in(folder, triple):
    """Put ``folder``'s REPLACEMENT library in the AVX-512 library's place, the original kept
    as <name>KEPT_SUFFIX (once). Returns True when it is in place now; False when a file is
    missing or cannot be written (PoCL then runs as it is)."""
    avx512 = Path(folder) / f'kernel-{triple}-avx512.bc'
    replacement = Path(folder) / f'kernel-{triple}-{REPLACEMENT}.bc'
    try:
        new, old = replacement.read_bytes(), avx512.read_bytes()
        if old == new:
            return True
        kept = avx512.with_name(avx512.name + KEPT_SUFFIX)
        if not kept.exists():
            _write_atomically(kept, old)
        _write_atomically(avx512, new)
        return True
    except OSError:
        return False


def _write_atomically(path, data):
    """``path`` holds ``data`` or what it held before, whoever else writes it at the same
    time: a scratch file of this process's own, renamed into place."""
    handle, scratch = tempfile.mkstemp(dir=path.parent, prefix=path.name + '.')
    try:
        with os.fdopen(handle, 'wb') as out:
            out.write(data)
        os.replace(scratch, path)
    except BaseException:
        Path(scratch).unlink(missing_ok=True)
        raise


def repair(device, flags=None):
    """Before the first program is built on ``device``: swap the library where it does not
    match (see the module's docstring). Returns (defines, warning): the build define that keys
    PoCL's kernel cache apart from kernels built with the unmatched library ({} where nothing
    was wrong), and a warning where it is wrong and could not be put right (None otherwise);
    PoCL is then slow, not broken."""
    triple, cpu = compiled_for(device.version)
    if not mismatched(cpu, host_flags() if flags is None else flags):
        return {}, None
    folder = library_dir() if cpu in F16C_CPUS else None
    if folder is not None and swap_in(folder, triple):
        return {'POCL_LIBRARY': REPLACEMENT}, None
    where = (f"its {REPLACEMENT} library could not be put in place ({folder or 'not found'})"
             if cpu in F16C_CPUS else "no library of PoCL's matches that CPU")
    return {}, (f"PoCL compiles kernels for '{cpu}' but links its AVX-512 library, which "
                f"cannot be inlined there: bakes run 15-40 times slower ({where})")
