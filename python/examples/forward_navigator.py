"""A navchat navigator in Python: forward whenever something is in view, else turn right; stop after
40 actions (the C++ `forward` policy, so the two can be compared game for game).

    /usr/bin/python3 forward_navigator.py --sim 127.0.0.1:50051 [--address 127.0.0.1:0]
"""
import navchat.agents


class Forward:
    def reset(self, episode, dialogue):
        """A new rollout: the target object, the dialogue so far (unused by this rule)."""
        self.target = episode.target

    def act(self, observation):
        if observation.steps >= 40:
            return "stop"
        return "forward" if observation.navigable else "right"

    def ask(self, observation, target, turn):
        return "where is the %s?" % target


if __name__ == "__main__":
    navchat.agents.main(Forward(), description=__doc__)
