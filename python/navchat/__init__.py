"""navchat from Python: clients of the simulator and the coordinator, agents served as navchat's
Navigator and Guide services, a gym-style environment over simulator sessions, and `python -m navchat
eval`, which writes the files `navchat eval` writes. docs/python.md has the quick start.

The gRPC stubs (navchat.v1.*_pb2) are generated at build time from proto/navchat/v1 and installed
beside these modules."""
from navchat.errors import Error
from navchat.simulator import ACTIONS, Simulator, action_of, action_name
from navchat.coordinator import Coordinator, game_options
from navchat.agents import AgentServer, EpisodeInfo, GuideClient, Limits, NavigatorClient, health, serve_guide, serve_navigator

__all__ = ["Error", "ACTIONS", "Simulator", "action_of", "action_name", "Coordinator", "game_options",
           "AgentServer", "EpisodeInfo", "Limits", "serve_navigator", "serve_guide", "NavigatorClient", "GuideClient",
           "health"]
__version__ = "0.1.0"
