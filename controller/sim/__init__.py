"""The simulator in one process, no bus: the session (:mod:`.session`), the one episode
loop (:mod:`.episodes`) and the Gymnasium environment (:mod:`.gym_env`, imported on
its own: it needs gymnasium)."""

from controller.sim.episodes import Episode, EpisodeResult, Policy, run_episode
from controller.sim.session import Observation, SimSession

__all__ = ["Episode", "EpisodeResult", "Observation", "Policy", "SimSession", "run_episode"]
