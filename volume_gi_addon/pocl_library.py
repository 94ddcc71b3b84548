"""PoCL's built-in function library, made to match the CPU its kernels are compiled for
(docs/design.md, "PoCL's built-in library").

PoCL 3.0's binary wheel picks its built-in library (``kernel-<triple>-<variant>.bc``) from the
CPU's feature flags, but compiles kernels for the CPU as its LLVM 14 names it. On a CPU with
AVX-512 that LLVM 14 does not know (AMD Zen 4 is named ``znver3``, which has none) the
AVX-512 library's functions need features the kernel lacks, so LLVM inlines none of them:
every ``fmin``, ``clamp`` or ``sqrt`` stays a call, nothing is vectorised, and every bake runs
15 to 40 times slower. ``repair`` then puts the AVX (F16C) variant, whose features every such
CPU has, in the AVX-512 library's place, keeping the original beside it.
"""

import os
import re
import shutil
from importlib.util import find_spec
from pathlib import Path

# LLVM 14's x86 CPU names with AVX-512, for which PoCL's AVX-512 library inlines.
AVX512_CPUS = frozenset({
    'knl', 'knm', 'skylake-avx512', 'skx', 'cascadelake', 'cooperlake', 'cannonlake',
    'icelake-client', 'icelake-server', 'tigerlake', 'rocketlake', 'sapphirerapids',
    'x86-64-v4'})
REPLACEMENT = 'avx_f16c'  # features of Sandy Bridge's successor: in every AVX-512 CPU's set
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
        new = replacement.read_bytes()
        if avx512.read_bytes() == new:
            return True
        kept = avx512.with_name(avx512.name + KEPT_SUFFIX)
        if not kept.exists():
            shutil.copyfile(avx512, kept)
        scratch = avx512.with_name(avx512.name + '.tmp')
        scratch.write_bytes(new)
        os.replace(scratch, avx512)
        return True
    except OSError:
        return False


def repair(device, flags=None):
    """Before the first program is built on ``device``: swap the library where it does not
    match (see the module's docstring). Returns (defines, warning): the build define that keys
    PoCL's kernel cache apart from kernels built with the unmatched library ({} where nothing
    was wrong), and a warning where it is wrong and could not be put right (None otherwise);
    PoCL is then slow, not broken."""
    triple, cpu = compiled_for(device.version)
    if not mismatched(cpu, host_flags() if flags is None else flags):
        return {}, None
    folder = library_dir()
    if folder is not None and swap_in(folder, triple):
        return {'POCL_LIBRARY': REPLACEMENT}, None
    return {}, (f"PoCL compiles kernels for '{cpu}' but links its AVX-512 library, which "
                "cannot be inlined there: bakes run 15-40 times slower. Volume GI could not "
                f"put its {REPLACEMENT} library in place ({folder or 'not found'})")
