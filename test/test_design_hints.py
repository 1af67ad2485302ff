"""A refused primary GPC on a delayed plant names a change that works (issue 25: the N2 hint
looped — each suggested gpc.n2 asked for one more, the inherited model.extra_delay being the
cause).  The suggested change is applied and the served primary law is re-checked
independently (python-control's sampled plant, test/law_checks.py)."""

import re

import pytest

from law_checks import independent_check
from rgpc_ros.core.config import validate
from rgpc_ros.core.design import design_all
from rgpc_ros.core.errors import DesignError

from process_helpers import PAPER_FLAT

pytestmark = pytest.mark.timeout(300)

def _suggested(message):
    """The 'checked: a = 1, b = 2 gives a stable loop' change of a refusal, as a dict."""
    m = re.search(r'checked: (.*?) gives a stable loop', message)
    assert m, message
    return {k: float(v) for k, v in (kv.split(' = ') for kv in m.group(1).split(', '))}


@pytest.mark.parametrize('overrides, cause', [
    ({'plant.delay': 4, 'gpc.n2': 11}, 'model.extra_delay = 1'),
    ({'plant.delay': 4, 'model.extra_delay': 0}, None),
])
def test_the_hint_names_a_change_that_stabilizes_the_primary(overrides, cause):
    p = validate(dict(PAPER_FLAT, **overrides))
    with pytest.raises(DesignError, match='does not stabilize') as err:
        design_all(p)
    msg = str(err.value)
    if cause:
        assert cause in msg and 'a delay the true plant does not have' in msg
    change = {k: (int(v) if k != 'gpc.lambda' else v) for k, v in _suggested(msg).items()}
    d = design_all(validate(dict(p, **change)))          # the primary is served now
    radius = independent_check(d, 'primary', p['plant.num'], p['plant.den'], p['plant.te'],
                               p['plant.delay'])[0]
    assert radius < 1.0, (change, radius)
