"""pocl_library: which CPUs get PoCL's AVX-512 built-in library where it cannot be inlined, the
swap that puts a matching one in its place, and that kernels built on this machine call no
built-in function (the symptom the swap removes)."""

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from volume_gi_addon import Engine, pocl_library

ZEN4_FLAGS = frozenset({'sse2', 'avx', 'avx2', 'f16c', 'fma', 'avx512f', 'avx512bw'})
TRIPLE = 'x86_64-unknown-linux-gnu'


def test_version_string_names_the_target_triple_and_cpu():
    assert pocl_library.compiled_for('OpenCL 3.0 PoCL HSTR: pthread-x86_64-unknown-linux-gnu-'
                                     'znver3') == (TRIPLE, 'znver3')
    assert pocl_library.compiled_for('OpenCL 3.0 PoCL HSTR: pthread-x86_64-pc-linux-gnu-'
                                     'skylake-avx512') == ('x86_64-pc-linux-gnu', 'skylake-avx512')
    assert pocl_library.compiled_for('OpenCL 3.0 CUDA') == (None, None)


@pytest.mark.parametrize('cpu, flags, expected', [
    ('znver3', ZEN4_FLAGS, True),              # AMD Zen 4 under LLVM 14
    ('znver3', ZEN4_FLAGS - {'avx512f'}, False),  # a real Zen 3
    ('generic', ZEN4_FLAGS, True),             # a CPU LLVM 14 does not know at all
    ('icelake-server', ZEN4_FLAGS, False),
    ('sapphirerapids', ZEN4_FLAGS, False),
    (None, ZEN4_FLAGS, False),                 # not PoCL's CPU device
])
def test_mismatch_is_avx512_flags_on_a_cpu_name_without_it(cpu, flags, expected):
    assert pocl_library.mismatched(cpu, flags) is expected


def test_host_flags_read_the_flags_line(tmp_path):
    info = tmp_path / 'cpuinfo'
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx512f\nbugs\t\t: none\n")
    assert pocl_library.host_flags(info) == {'fpu', 'sse2', 'avx512f'}
    assert pocl_library.host_flags(tmp_path / 'missing') == frozenset()


def _libraries(folder):
    for variant, body in (('avx512', b'wide'), (pocl_library.REPLACEMENT, b'narrow')):
        (folder / f'kernel-{TRIPLE}-{variant}.bc').write_bytes(body)
    return folder / f'kernel-{TRIPLE}-avx512.bc'


def test_swap_keeps_the_original_once_and_is_idempotent(tmp_path):
    avx512 = _libraries(tmp_path)
    assert pocl_library.swap_in(tmp_path, TRIPLE)
    kept = avx512.with_name(avx512.name + pocl_library.KEPT_SUFFIX)
    assert avx512.read_bytes() == b'narrow' and kept.read_bytes() == b'wide'
    assert pocl_library.swap_in(tmp_path, TRIPLE)  # again: nothing more changes
    assert avx512.read_bytes() == b'narrow' and kept.read_bytes() == b'wide'
    avx512.write_bytes(b'reinstalled')  # the wheel put back: swapped again, the first kept
    assert pocl_library.swap_in(tmp_path, TRIPLE)
    assert avx512.read_bytes() == b'narrow' and kept.read_bytes() == b'wide'
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [avx512.name, kept.name, f'kernel-{TRIPLE}-{pocl_library.REPLACEMENT}.bc'])


def test_a_swap_that_cannot_write_changes_nothing(tmp_path, monkeypatch):
    avx512 = _libraries(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())

    def refuse(*_):
        raise PermissionError("read-only")
    monkeypatch.setattr(pocl_library.os, 'replace', refuse)
    assert not pocl_library.swap_in(tmp_path, TRIPLE)
    assert avx512.read_bytes() == b'wide'
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no scratch file left


def test_swap_without_a_replacement_changes_nothing(tmp_path):
    avx512 = tmp_path / f'kernel-{TRIPLE}-avx512.bc'
    avx512.write_bytes(b'wide')
    assert not pocl_library.swap_in(tmp_path, TRIPLE)
    assert [p.name for p in tmp_path.iterdir()] == [avx512.name]


class _Device:
    version = f'OpenCL 3.0 PoCL HSTR: pthread-{TRIPLE}-znver3'


def test_repair_returns_the_cache_key_define_or_a_warning(tmp_path, monkeypatch):
    _libraries(tmp_path)
    monkeypatch.setattr(pocl_library, 'library_dir', lambda: tmp_path)
    assert pocl_library.repair(_Device(), ZEN4_FLAGS) == (
        {'POCL_LIBRARY': pocl_library.REPLACEMENT}, None)
    assert pocl_library.repair(_Device(), ZEN4_FLAGS - {'avx512f'}) == ({}, None)
    monkeypatch.setattr(pocl_library, 'library_dir', lambda: None)
    defines, warning = pocl_library.repair(_Device(), ZEN4_FLAGS)
    assert defines == {} and 'znver3' in warning and '15-40 times slower' in warning
    # A CPU LLVM 14 does not know compiles for 'generic', which no library matches: it is
    # told so, and nothing is swapped.
    monkeypatch.setattr(pocl_library, 'library_dir', lambda: tmp_path)
    unknown = type('D', (), {'version': f'OpenCL 3.0 PoCL HSTR: pthread-{TRIPLE}-generic'})()
    defines, warning = pocl_library.repair(unknown, ZEN4_FLAGS)
    assert defines == {} and "no library of PoCL's matches" in warning


CALLS = re.compile(r'\b(?:call|jmp)q?\s+\S*\s*<(_Z\d+_cl_\w+)(?:@plt)?>')


def test_kernels_built_here_inline_the_built_in_library():
    """The symptom itself: a kernel using fmin, clamp and sqrt, built with the Engine's
    options on this machine, calls none of PoCL's _cl_ built-ins (they are inlined). With the
    unmatched library on a Zen 4 machine it called all three."""
    objdump = shutil.which('objdump')
    assert objdump, "binutils' objdump is needed to read the built kernel"
    engine = Engine()
    engine.queue  # the context: the engine repairs the library here
    import pyopencl as cl
    src = ("__kernel void probe(__global float *a) { int i = get_global_id(0); float x = a[i];"
           " for (int k = 0; k < 64; ++k) x = clamp(sqrt(x * 0.5f + 0.25f), 0.0f, fmin(x, 2.0f));"
           " a[i] = x; }")
    options = ['-D%s=%s' % kv for kv in engine._library[0].items()]
    program = cl.Program(engine.queue.context, src).build(options=options)
    data = np.ones(64, np.float32)
    buf = cl.Buffer(engine.queue.context, cl.mem_flags.COPY_HOST_PTR, hostbuf=data)
    cl.Kernel(program, 'probe')(engine.queue, (64,), (64,), buf)
    cl.enqueue_copy(engine.queue, data, buf)
    assert np.isfinite(data).all()
    # PoCL keeps a program's bitcode (which its binary bundles) and its kernels' binaries in
    # one cache folder.
    cache = Path(os.environ.get('POCL_CACHE_DIR', Path.home() / '.cache' / 'pocl'))
    bitcode = program.get_info(cl.program_info.BINARIES)[0]
    folders = [p.parent for p in cache.rglob('program.bc') if p.read_bytes() in bitcode]
    built = [so for folder in folders for so in folder.rglob('probe.so')]
    assert built, f"PoCL's cache ({cache}) holds no binary of the probe kernel"
    disassembly = subprocess.run([objdump, '-d', str(built[0])], capture_output=True,
                                 text=True).stdout
    assert 'probe' in disassembly and not CALLS.findall(disassembly)
