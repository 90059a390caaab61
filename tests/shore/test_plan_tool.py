"""``usv plan``'s exit status by what comes back on usv/plan/path, against stand-in queryables
on a real router: a plan_error is a refusal (3); Zenoh's own error reply is no answer (4)."""

from __future__ import annotations

import zenoh

from schemas.registry import PATH, PLAN_ERROR, example
from tests.conftest import wait_until
from usv.codec import encode
from usv.session import ZenohSettings, open_session
from usv.shore import plan

TO = ["--to", "50.35,-4.15"]


def _answered(router: str) -> bool:
    """Whether a probe query gets any reply: the stand-in queryable's declaration has reached
    the router (with none, a get has no reply at all, which is exit 4 whatever the fix)."""
    with open_session(ZenohSettings(connect=[router])) as probe:
        return bool(list(probe.get(PATH.key, timeout=0.5)))


def test_zenoh_timeout_reply_is_no_answer(router: str, capsys) -> None:
    # a planner that is matched but does not answer in time: Zenoh itself replies with an error
    # whose payload is b"Timeout", which is not a plan_error
    held: list[zenoh.Query] = []
    with open_session(ZenohSettings(connect=[router])) as vessel:
        q = vessel.declare_queryable(PATH.key, held.append)  # keeps each query unanswered
        assert wait_until(lambda: _answered(router), 10)
        n = len(held)
        code = plan.main([*TO, "--timeout", "0.5", "-e", router])
        assert len(held) > n  # usv plan's query did reach the queryable
        err = capsys.readouterr().err
        assert code == plan.EXIT_NO_ANSWER, err
        assert "no planner answered" in err
        for query in held:
            query.drop()
        q.undeclare()


def test_plan_error_reply_is_a_refusal(router: str, capsys) -> None:
    body = encode(PLAN_ERROR.schema, example(PLAN_ERROR.schema))

    def refuse(query: zenoh.Query) -> None:
        query.reply_err(body)
        query.drop()

    with open_session(ZenohSettings(connect=[router])) as vessel:
        q = vessel.declare_queryable(PATH.key, refuse)
        assert wait_until(lambda: _answered(router), 10)
        code = plan.main([*TO, "--timeout", "10", "-e", router])
        err = capsys.readouterr().err
        assert code == plan.EXIT_PLAN_ERROR, err
        assert "planner refused the request:" in err and "[goal_on_land]" in err
        q.undeclare()


def test_no_planner_in_the_namespace_says_the_key_and_how_long(router: str, capsys) -> None:
    # a review: "within 30 s" was printed after 1.7 s, and the key without its namespace
    code = plan.main([*TO, "--timeout", "30", "-e", router, "--namespace", "nobody"])
    err = capsys.readouterr().err
    assert code == plan.EXIT_NO_ANSWER, err
    assert f"no planner answered on nobody/{PATH.key} (after " in err
    assert "of --timeout 30 s" in err
