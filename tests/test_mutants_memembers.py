"""A Model Exchange member's raw calls that no test FMU makes fail (issue 26): the status
checks of fmi2CompletedIntegratorStep and fmi2GetNominalsOfContinuousStates, and the
nominals that are no usable scale (not finite, not positive: 1 instead). Pure layer: the
member mixin on a stand-in for the FMU's C functions."""
from __future__ import annotations

import ctypes
import math
from typing import Any

import pytest

from ftcosim.master.memembers import _Me2Member, _MemberMixin
from ftcosim.master.slaves import RawCall


class _Failed(Exception):
    pass


class _Member(_MemberMixin):
    ME_NAMES = _Me2Member.ME_NAMES

    def __init__(self, status: int, nominals: list[float]) -> None:
        self.status, self.values, self.called = status, nominals, []
        self._c = object()

    def _fn(self, name: str) -> Any:
        def fn(c: Any, buf: Any, n: ctypes.c_size_t) -> int:
            self.called.append((name, n.value))
            for i, v in enumerate(self.values[:n.value]):
                buf[i] = v
            return self.status
        return fn

    def failure(self, name: str, status: Any) -> Exception:
        return _Failed(name, status)


def test_nominals_that_are_no_scale_count_as_1() -> None:
    m = _Member(0, [1e-3, math.nan, -2.0, 0.0, math.inf, 5.0])
    assert m.nominals(6) == [1e-3, 1.0, 1.0, 1.0, 1.0, 5.0]
    assert m.called == [("fmi2GetNominalsOfContinuousStates", 6)]


def test_no_states_no_call() -> None:
    m = _Member(0, [])
    assert m.nominals(0) == []
    assert m.called == []


@pytest.mark.parametrize(("status", "fails"), [(0, False), (1, False), (2, True), (3, True)])
def test_nominals_fail_from_status_error_on(status: int, fails: bool) -> None:
    m = _Member(status, [2.0])
    if fails:
        with pytest.raises(_Failed) as info:
            m.nominals(1)
        assert info.value.args == ("fmi2GetNominalsOfContinuousStates", status)
    else:  # a warning is no failure
        assert m.nominals(1) == [2.0]


@pytest.mark.parametrize(("status", "fails"), [(0, False), (1, False), (2, True), (4, True)])
def test_completed_integrator_step_fails_from_status_error_on(status: int,
                                                              fails: bool) -> None:
    m = _Member(status, [])
    m._enter, m._terminate = ctypes.c_int(1), ctypes.c_int(0)
    call = RawCall(lambda *args: status, (), "fmi2CompletedIntegratorStep")
    if fails:
        with pytest.raises(_Failed) as info:
            m.completed(call)
        assert info.value.args == ("fmi2CompletedIntegratorStep", status)
    else:
        assert m.completed(call) == (True, False)
