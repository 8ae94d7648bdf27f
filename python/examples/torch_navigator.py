"""A navchat navigator in PyTorch (Debian's python3-torch; nothing is loaded from the network): a small
network scores the six actions from features of the current view, and the package takes the argmax (or
samples, for RMM's sampled rollouts) and reports each action's log-probability.

The weights are set by hand, not trained: they encode "forward when something is in view, else turn
right; stop after 40 actions", so its greedy policy plays the same games as the C++ `forward` navigator
(tests/python_agents_test.py checks it). Replace TinyPolicy with a trained model to evaluate your own.

    /usr/bin/python3 torch_navigator.py --sim HOST:PORT
"""
import torch

import navchat.agents


class TinyPolicy(torch.nn.Module):
    # [navigable?, steps >= 40, elevation, bias] -> linear -> log_softmax over (left, right, up, down, forward, stop)
    def __init__(self):
        super().__init__()
        self.linear = torch.nn.Linear(4, 6)
        with torch.no_grad():
            self.linear.weight.zero_()
            self.linear.bias.copy_(torch.tensor([0.0, 2.0, 0.0, 0.0, 0.0, 0.0]))  # turn right by default
            self.linear.weight[4, 0] = 4.0   # forward when something is in view
            self.linear.weight[5, 1] = 20.0  # stop after 40 actions

    def forward(self, x):
        return torch.log_softmax(self.linear(x), dim=-1)


class TorchNavigator:
    def __init__(self, model):
        self.model = model.eval()

    def reset(self, episode, dialogue):
        pass

    def log_probs(self, observation):
        x = torch.tensor([[1.0 if observation.navigable else 0.0, 1.0 if observation.steps >= 40 else 0.0,
                           observation.elevation, 1.0]])
        with torch.no_grad():
            return self.model(x)[0].tolist()


if __name__ == "__main__":
    torch.manual_seed(0)
    navchat.agents.main(TorchNavigator(TinyPolicy()), description=__doc__)
