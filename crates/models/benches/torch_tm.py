"""PyTorch's baseline for `benches/train_tm.rs`: the trajectory model's training epoch in torch.

The same network and training as `TrajectoryModel::train` on the same shape: the input
`[s(0), s(T)]` (`--inputs` features) expanded to `--steps` steps, `torch.nn.LSTM` or `torch.nn.GRU`
(`--layers` x `--units`, batch first), the time-distributed `Linear(units, units)` + tanh, then one
head per state group (`Linear(units, 20)` + tanh, `Linear(20, group size)`), the mean over heads of
each head's MSE (Eq. 4.11), Adam 1e-3 on batches of `--batch`, over `--sequences` random
sequences. Prints one line, `sequences_per_s <best of three epochs after a warm-up>`.

Run by the bench when a Python with torch is found; torch is never a dependency of the project.
"""

import argparse
import time

import torch


class Tm(torch.nn.Module):
    def __init__(self, cell, inputs, units, layers, heads, head_hidden):
        super().__init__()
        rnn = {"lstm": torch.nn.LSTM, "gru": torch.nn.GRU}[cell]
        self.rnn = rnn(inputs, units, layers, batch_first=True)
        self.trunk = torch.nn.Linear(units, units)
        self.heads = torch.nn.ModuleList(
            torch.nn.Sequential(
                torch.nn.Linear(units, head_hidden), torch.nn.Tanh(), torch.nn.Linear(head_hidden, size)
            )
            for size in heads
        )

    def forward(self, x, steps):
        seq = x.unsqueeze(1).expand(-1, steps, -1)
        h, _ = self.rnn(seq)
        h = torch.tanh(self.trunk(h))
        return [head(h) for head in self.heads]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cell", choices=["lstm", "gru"], required=True)
    p.add_argument("--inputs", type=int, required=True)
    p.add_argument("--units", type=int, required=True)
    p.add_argument("--layers", type=int, required=True)
    p.add_argument("--heads", required=True, help="comma-separated group sizes")
    p.add_argument("--head-hidden", type=int, default=20)
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--batch", type=int, required=True)
    p.add_argument("--sequences", type=int, required=True)
    p.add_argument("--threads", type=int, required=True)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    heads = [int(s) for s in a.heads.split(",")]
    model = Tm(a.cell, a.inputs, a.units, a.layers, heads, a.head_hidden)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = torch.rand(a.sequences, a.inputs) * 2 - 1
    targets = [torch.rand(a.sequences, a.steps, g) * 2 - 1 for g in heads]

    def epoch():
        order = torch.randperm(a.sequences)
        for i in range(0, a.sequences, a.batch):
            idx = order[i : i + a.batch]
            outs = model(x[idx], a.steps)
            loss = sum(torch.mean((o - t[idx]) ** 2) for o, t in zip(outs, targets)) / len(heads)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

    epoch()
    best = 0.0
    for _ in range(3):
        t = time.perf_counter()
        epoch()
        best = max(best, a.sequences / (time.perf_counter() - t))
    print(f"sequences_per_s {best:.1f}")


if __name__ == "__main__":
    main()
