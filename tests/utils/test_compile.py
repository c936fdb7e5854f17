import pytest
import torch

from dexdribbler.utils.compile import MaybeCompiled


def _breaks_the_graph(x: torch.Tensor) -> torch.Tensor:
    # a data-dependent Python branch: no whole graph, so fullgraph compilation fails
    return x + 1.0 if float(x.sum()) > 0 else x - 1.0


def test_a_failed_compile_warns_once_and_stays_eager() -> None:
    fn = MaybeCompiled(_breaks_the_graph, enabled=True)
    x = torch.ones(3)
    with torch.no_grad():
        with pytest.warns(RuntimeWarning, match="_breaks_the_graph failed"):
            out = fn(x)
        assert torch.equal(out, x + 1.0)
        assert not fn.compiled
        assert torch.equal(fn(-x), -x - 1.0)  # eager from now on, no second warning


def test_calls_with_gradients_run_eagerly() -> None:
    fn = MaybeCompiled(_breaks_the_graph, enabled=True)
    x = torch.ones(3)
    assert torch.equal(fn(x), x + 1.0)  # grad enabled: eager, so no compile and no warning
    assert fn.compiled


def test_disabled_is_the_function_itself() -> None:
    fn = MaybeCompiled(_breaks_the_graph, enabled=False)
    with torch.no_grad():
        assert torch.equal(fn(torch.ones(2)), torch.full((2,), 2.0))
    assert not fn.compiled


def test_an_error_after_a_successful_compile_propagates() -> None:
    fn = MaybeCompiled(lambda a, b: a * b, enabled=True, name="product")
    with torch.inference_mode():
        assert torch.equal(fn(torch.ones(4), torch.full((4,), 3.0)), torch.full((4,), 3.0))
        with pytest.raises(RuntimeError):
            fn(torch.ones(4), torch.ones(5))  # a shape error is the caller's, not a compile failure
