"""The #W lost-steps reply: round trip and malformed lines."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from spmctl import protocol as P


@given(st.integers(0, 2**40), st.integers(0, 2), st.integers(-10**6, 10**6), st.integers(0, 1))
def test_round_trip(t_us, actuator, microsteps, repaired):
    r = P.LostSteps(t_us, actuator, microsteps, repaired)
    assert P.parse_reply(P.encode_reply(r)) == r


@pytest.mark.parametrize("line", ["#W1,3,5,1", "#W1,0,5", "#W-1,0,5,1", "#W1,0,x,1",
                                  "#W1,0,5,2"])
def test_malformed_is_bad_reply(line):
    assert isinstance(P.parse_reply(line), P.BadReply)
