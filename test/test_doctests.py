"""The examples in the public core API's docstrings run and give what they say."""

import doctest
import warnings

import pytest

from rgpc_ros.core.analysis import analyze_law
from rgpc_ros.core.design import design_all
from rgpc_ros.core.robustness import sweep
from rgpc_ros.core.rst import RuntimeLaw
from rgpc_ros.core.simulate import simulate

pytestmark = pytest.mark.timeout(120)


@pytest.mark.parametrize('obj', [design_all, analyze_law, simulate, sweep, RuntimeLaw],
                         ids=lambda o: o.__name__)
def test_docstring_examples(obj):
    tests = [t for t in doctest.DocTestFinder(recurse=False).find(obj) if t.examples]
    assert tests, f'{obj.__name__} has no example'
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        for t in tests:
            runner.run(t)
    assert runner.failures == 0
