#!/usr/bin/python3
"""PyTorch reference of one training step, for bench/model_bench.cc (run with /usr/bin/python3).

Mirrors the C++ step exactly: the DescriptorNet (scripts/import_weights.py's
DescriptorNetReference: ResNet FCN, output stride 8, 1x1 head, bilinear upsampling with
align_corners), BatchNorm in training mode, one image pair per step as a batch of 2, and a
pixelwise contrastive loss on random pixels:
  matches:      M random pixels in A and M in B;   L_match = mean_i |f_A(a_i) - f_B(b_i)|^2
  non-matches:  K random pixels in B per match;    L_non = sum max(0, 0.5 - d)^2 / #(terms > 0)
  loss = L_match + L_non; backward; Adam (lr 1e-4, weight decay 1e-4) step.
Prints one line per configuration:
  PYTORCH_STEP backbone=resnet34 width=640 height=480 s_per_step=4.31 cpu_s_per_step=8.4 loss=...
(wall-clock and process-CPU seconds per step, mean over the timed steps).
"""

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
import import_weights  # noqa: E402  (DescriptorNetReference)


def contrastive_loss(descriptors, matches, non_matches_per_match, margin=0.5):
    dim, height, width = descriptors.shape[1:]
    pixels = height * width
    flat_a = descriptors[0].reshape(dim, pixels)
    flat_b = descriptors[1].reshape(dim, pixels)
    index_a = torch.randint(pixels, (matches,))
    index_b = torch.randint(pixels, (matches,))
    index_non = torch.randint(pixels, (matches * non_matches_per_match,))
    a = flat_a.index_select(1, index_a)
    b = flat_b.index_select(1, index_b)
    match_loss = (a - b).pow(2).sum(0).mean()
    a_repeated = a.repeat_interleave(non_matches_per_match, dim=1)
    non = flat_b.index_select(1, index_non)
    distance = (a_repeated - non).pow(2).sum(0).add(1e-12).sqrt()
    hinge = torch.relu(margin - distance).pow(2)
    hard = (hinge > 0).sum().clamp(min=1)
    return match_loss + hinge.sum() / hard


def time_steps(backbone, width, height, steps, warmup, dim, matches, non_matches, seed):
    torch.manual_seed(seed)
    net = import_weights.DescriptorNetReference(backbone, dim)
    net.train()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4, weight_decay=1e-4)
    rgb = torch.randint(0, 256, (2, height, width, 3), dtype=torch.uint8)
    elapsed = 0.0
    cpu = 0.0
    for step in range(warmup + steps):
        start = time.perf_counter()
        cpu_start = time.process_time()
        optimizer.zero_grad()
        descriptors = net(net.normalize_images(rgb))
        loss = contrastive_loss(descriptors, matches, non_matches)
        loss.backward()
        optimizer.step()
        if step >= warmup:
            elapsed += time.perf_counter() - start
            cpu += time.process_time() - cpu_start
    return elapsed / steps, cpu / steps, float(loss)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--configs", default="resnet34:640x480,resnet34:320x240,resnet18:320x240")
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dim", type=int, default=3)
    parser.add_argument("--matches", type=int, default=5000)
    parser.add_argument("--non-matches", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    for config in args.configs.split(","):
        backbone, size = config.split(":")
        width, height = (int(x) for x in size.split("x"))
        seconds, cpu_seconds, loss = time_steps(backbone, width, height, args.steps, args.warmup, args.dim,
                                   args.matches, args.non_matches, args.seed)
        print(f"PYTORCH_STEP backbone={backbone} width={width} height={height} "
              f"s_per_step={seconds:.4f} cpu_s_per_step={cpu_seconds:.4f} loss={loss:.4f}",
              flush=True)


if __name__ == "__main__":
    main()
