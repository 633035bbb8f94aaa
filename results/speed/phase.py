import sys, time, collections, os
root = sys.argv[1]; sys.path.insert(0, root)
import vgpa_cli.methods.vgpa.algorithm1 as alg
import vgpa_cli.methods.vgpa.episode as E
T = collections.Counter(); N = collections.Counter()
def wrap(mod, name, key):
    f = getattr(mod, name)
    def g(*a, **k):
        t = time.perf_counter()
        try: return f(*a, **k)
        finally: T[key] += time.perf_counter() - t; N[key] += 1
    setattr(mod, name, g)
for name, key in (("validate", "validate"), ("optimise", "optimise"), ("save_checkpoint", "checkpoint"), ("record_episode", "db")):
    if hasattr(alg, name): wrap(alg, name, key)
if hasattr(alg, "play_episodes"): wrap(alg, "play_episodes", "play"); wrap(alg, "apply_episode", "apply")
else: wrap(alg, "run_episode", "play")
from vgpa_cli.training.config import preset_config
from vgpa_cli.db.store import Store
from vgpa_cli.training.runner import start_run
cfg = preset_config("default", run={"epochs": int(sys.argv[2])})
store = Store(f"sqlite:////tmp/phase-{os.getpid()}.db")
t = time.perf_counter()
rid = start_run(cfg, store, __import__('pathlib').Path(f"/tmp/phase-runs-{os.getpid()}"))
total = time.perf_counter() - t
steps = store.get_run(rid).env_steps
print(f"total {total:.1f} s, env steps {steps}")
for k, v in T.most_common(): print(f"  {k:10s} {v:7.1f} s  ({N[k]} calls)")
