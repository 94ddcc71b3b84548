"""The stability report (tools/stability.py): every failure mode within its bound, and the
known failures still failing as measured (so a fix shows up here as a change to make)."""

from tools import stability

import reference as ref


def test_every_failure_mode_is_within_its_bound_or_a_known_failure():
    rows = stability.run(ref.engine())
    over = [(r.mode, r.method, r.measured) for r in rows if not r.ok]
    assert over == []
    known = {(r.mode, r.method): r.measured > r.bound for r in rows if r.known_failure}
    # All still fail as measured (README, Known limits); when one passes, drop its flag.
    assert known == {('mirrored scene', 'sky'): True,
                     ('mirrored scene', 'slices (stack)'): True,
                     ('inside an open box', 'sky'): True}
