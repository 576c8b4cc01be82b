#!/usr/bin/env bash
# Install slip-envs as a user would, into fresh venvs outside the repository, and check
# that (1) the core install pulls no torch, CUDA or stable-baselines3 and runs the envs,
# rendering and the analysis; (2) the [train] extra plus the console script trains a
# short PPO run. Usage: tools/check_install.sh [WORKDIR]   (make install-check)
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
work=${1:-$(mktemp -d)}
py=${PYTHON:-python3}
echo "== core install into $work/core"
"$py" -m venv "$work/core"
"$work/core/bin/pip" install --quiet "$repo"
if "$work/core/bin/pip" list 2>/dev/null | grep -i -E '^(torch|stable.baselines3|nvidia-)'; then
  echo "FAIL: the core install pulled the training stack"; exit 1
fi
du -sh "$work/core"
(cd "$work" && "$work/core/bin/python" - <<'PY'
import sys, numpy as np, gymnasium as gym
import slip_envs
for env_id in slip_envs.ENV_IDS:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(5):
        *_, term, trunc, info = env.step(env.action_space.sample())
        if term:
            break
    print(env_id, env.render().shape)
from slip_envs.analysis import find_fixed_point
from slip_envs.models import SLIP
m = SLIP()
fp = find_fixed_point(m, [0.95, 5.1], [np.deg2rad(68)], energy=m.energy([1.0, 5.0]))
print("SLIP 68 deg gait", fp.state, "multiplier", fp.nontrivial)
assert fp.converged and "torch" not in sys.modules
try:
    import slip_envs.agents.ppo  # noqa: F401
except ImportError as exc:
    print("without [train]:", exc)
else:
    raise SystemExit("slip_envs.agents.ppo imported without the [train] extra")
PY
)
"$work/core/bin/slip-envs-analysis" fixed-points --beta 68 --out "$work/fp" | tail -3
echo "== [train] install into $work/train"
"$py" -m venv "$work/train"
"$work/train/bin/pip" install --quiet -c "$repo/constraints.txt" "$repo[train]"
(cd "$work" && "$work/train/bin/slip-envs-train" --env slip_envs/SLIP-v0 --timesteps 2048 \
    --eval-episodes 2 --out "$work/run" | tail -5)
test -f "$work/run/report.json" && echo "OK: report at $work/run/report.json"
