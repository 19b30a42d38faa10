"""Clean a word written on the board (examples/data/word.png) with a raster. [--out DIR]"""
import sys
from pathlib import Path

from qpwipe.apps.files import write_npz
from qpwipe.apps.wipe import WipeLog, compute_metrics
from qpwipe.backends.mujoco import MujocoBackend
from qpwipe.backends.mujoco.config import SceneConfig
from qpwipe.behaviours import Board, WipingBehaviour, WipingConfig, plan_wipe
from qpwipe.control.controller import Controller
from qpwipe.motion.ink import InkImage
from qpwipe.realtime.loop import ControlLoop, LoopConfig

word = Path(__file__).parent / "data" / "word.png"  # "HELLO": its dark pixels are the ink
ink = InkImage(word, size_m=(0.30, 0.09), origin_m=(0.0, 0.0)).rasterize(0.005)  # board frame
config = WipingConfig(pattern="raster")  # overlap 0.2, 0.15 m/s and 0.5 m/s^2 in contact
plan = plan_wipe(ink, config)  # a boustrophedon per letter, ordered, slides between them
print(f"{ink.n_cells} inked cells, {len(plan.passes)} passes, {plan.contact_length_m:.2f} m, "
      f"at least {plan.time_lower_bound_s():.1f} s")

backend = MujocoBackend(SceneConfig(ink_mask=ink))  # the simulator wipes the same cells
behaviour = WipingBehaviour(Controller(), Board(), config, plan=plan)
log = WipeLog(40_000, behaviour)
loop = ControlLoop(behaviour, backend, LoopConfig(realtime=False), on_cycle=log.record)
loop.run(39_000, should_stop=lambda: behaviour.done or behaviour.fault_reason is not None)

metrics = compute_metrics(log, behaviour, behaviour.controller.robot)
wiped_t = backend.ink.first_wiped_t()
clean_s = wiped_t.max() - behaviour.phase_starts["WIPE"]  # NaN while a cell is left
print(f"coverage {backend.coverage:.3f}, clean {clean_s:.1f} s after the first contact, "
      f"tracking {metrics['tracking_rms_mm']:.2f} mm RMS, contact lost "
      f"{metrics['contact_lost_ms']:.0f} ms, fault: {behaviour.fault_reason}")
write_npz(Path(sys.argv[-1] if "--out" in sys.argv else "runs", "clean_word.npz"), log.arrays())
sys.exit(not (behaviour.done and backend.coverage >= 0.98 and metrics["contact_lost_ms"] == 0))
