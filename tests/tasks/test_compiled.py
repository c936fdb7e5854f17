import pytest
import torch

from dexdribbler.sim.world import WorldCfg
from dexdribbler.tasks.config import DribbleEnvCfg
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.utils.threads import torch_threads


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["go1", "nao"])
def test_compiled_env_steps_like_the_eager_one(robot: str) -> None:
    """The same seed and actions: the same episode ends and, up to float rounding, the same
    observations, rewards and metrics (kick-offs, DR resets and camera frames included). The
    NAO: a robot whose actuated joints are not contiguous in ``qpos`` (a passive joint between)."""
    torch._dynamo.reset()  # Dynamo's recompile limit counts every env compiled before in this process
    n = 32
    cfg = DribbleEnvCfg(world=WorldCfg(robot=robot))
    eager = DribbleEnv(cfg, n, seed=3, threads=1)
    compiled = DribbleEnv(cfg, n, seed=3, threads=1, compile_math=True)
    gen = torch.Generator().manual_seed(0)
    ended = 0
    with torch_threads(1), torch.inference_mode():
        for step in range(60):
            actions = 0.8 * torch.randn(n, eager.num_actions, generator=gen)
            obs_e, rew_e, done_e, extras_e = eager.step(actions)
            obs_c, rew_c, done_c, extras_c = compiled.step(actions)
            assert torch.equal(done_e, done_c), step
            assert torch.equal(extras_e["time_outs"], extras_c["time_outs"])
            torch.testing.assert_close(rew_c, rew_e, atol=1e-5, rtol=1e-4)
            for group in ("policy", "critic", "estimator"):
                torch.testing.assert_close(obs_c[group], obs_e[group], atol=1e-4, rtol=1e-4)
            for key, value in extras_e["log"].items():
                assert extras_c["log"][key] == pytest.approx(float(value), rel=1e-4, abs=1e-5), key
            ended += int(done_e.sum())
    assert compiled.math_compiled  # no function fell back to eager
    assert not eager.math_compiled
    assert ended > 0  # resets were part of the comparison
