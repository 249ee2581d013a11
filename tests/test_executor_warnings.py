"""What a Dask worker sends back of its warnings (granpde.executor)."""

from __future__ import annotations

import pickle
import warnings

from granpde.executor import _recording_warnings, _warn_again


def _repeating(batch):
    for _ in range(1000):  # a warning in a kernel's loop
        warnings.warn("overflow", RuntimeWarning, stacklevel=1)
    warnings.warn("other", RuntimeWarning, stacklevel=1)
    return batch


def test_a_repeated_warning_is_sent_once():
    result, caught = _recording_warnings(_repeating, [3])
    assert result == [3]
    assert sorted(str(c[0]) for c in caught) == ["other", "overflow"]
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        _warn_again(pickle.loads(pickle.dumps(caught)), {})
    assert [w.filename for w in record] == [__file__, __file__]
