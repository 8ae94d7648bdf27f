"""A navchat guide in Python: names the next step of the planner view ("go forward", "turn left") and
says when the goal is reached.

    /usr/bin/python3 scripted_guide.py --sim HOST:PORT --token-file LOGS/guide.token
"""
import math

import navchat.agents


class NextStep:
    def answer(self, question, planner_view, observation, target, dialogue):
        if len(planner_view.path) <= 1:
            return "you are there: the %s is here" % target
        nxt = planner_view.path[1]
        for n in observation.navigable:
            if n.viewpoint == nxt:
                turn = math.degrees(n.rel_heading)
                if abs(turn) <= 30:
                    return "go forward"
                return "turn %s and go on" % ("right" if turn > 0 else "left")
        return "turn around, the %s is behind you" % target


if __name__ == "__main__":
    navchat.agents.main(NextStep(), kind="guide", description=__doc__)
