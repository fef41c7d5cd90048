#!/usr/bin/python3
"""PyTorch reference of the training step and of inference, for bench/model_bench.cc.

Run with /usr/bin/python3 (Debian's python3-torch). Mirrors the C++ side op for op:
- networks: scripts/import_weights.py's DescriptorNetReference (the paper's ResNet FCN, output
  stride 8, 1x1 head, bilinear upsampling with align_corners) and FpnReference below (the
  cpu-default preset's ResNet + feature-pyramid decoder, core/model/descriptor_net.cc kFpn);
  BatchNorm in training mode for steps, eval mode for inference.
- "contrastive" step (the paper's configurations): one image pair as a batch of 2, M random
  matches, K random non-matches per match:
    L = mean_i |f_A(a_i) - f_B(b_i)|^2 + sum max(0, 0.5 - d)^2 / #(terms > 0)
- "ntxent" step (the cpu-default preset): P pairs as a batch of 2P, unit descriptors, per pair
  M matches against a pool of K pixels of B: logits [a.b_true, a.pool] / T, cross entropy.
- Adam (lr 1e-4, weight decay 1e-4).
Precisions: fp32 (NCHW, as the C++ fp32 path), bf16 (torch.autocast("cpu", bfloat16) around the
network, channels-last weights and inputs, loss in float32): PyTorch's best CPU configuration.
Prints one line per configuration and precision:
  PYTORCH_STEP name=r34_640 precision=bf16 s_per_step=... cpu_s_per_step=... loss=...
(wall-clock and process-CPU seconds per step or per inference, mean over the timed ones).
"""

import argparse
import contextlib
import os
import sys
import time

import torch
import torch.nn.functional as F
import torchvision

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts"))
import import_weights  # noqa: E402  (DescriptorNetReference)


class FpnReference(torch.nn.Module):
    """Twin of DescriptorNetImpl with Decoder::kFpn (plain stride-32 ResNet, FPN to stride 4)."""

    def __init__(self, backbone="resnet18", descriptor_dim=16, channels=96, normalize=True):
        super().__init__()
        resnet = getattr(torchvision.models, backbone)()
        self.conv1, self.bn1 = resnet.conv1, resnet.bn1
        self.layer1, self.layer2 = resnet.layer1, resnet.layer2
        self.layer3, self.layer4 = resnet.layer3, resnet.layer4
        self.lateral1 = torch.nn.Conv2d(64, channels, 1)
        self.lateral2 = torch.nn.Conv2d(128, channels, 1)
        self.lateral3 = torch.nn.Conv2d(256, channels, 1)
        self.lateral4 = torch.nn.Conv2d(512, channels, 1)
        self.smooth = torch.nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.smooth_bn = torch.nn.BatchNorm2d(channels)
        self.head = torch.nn.Conv2d(channels, descriptor_dim, 1)
        self.normalize = normalize
        mean, std = import_weights.IMAGE_MEAN, import_weights.IMAGE_STD
        self.register_buffer("_mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)

    def normalize_images(self, rgb_uint8_nhwc):
        return (rgb_uint8_nhwc.permute(0, 3, 1, 2).float() / 255.0 - self._mean) / self._std

    def forward(self, images):
        height, width = images.shape[2:]
        x = F.relu(self.bn1(self.conv1(images)))
        x = F.max_pool2d(x, kernel_size=3, stride=2, padding=1)
        c1 = self.layer1(x)
        c2 = self.layer2(c1)
        c3 = self.layer3(c2)
        c4 = self.layer4(c3)

        def up_add(coarse, fine):
            return fine + F.interpolate(coarse, size=fine.shape[2:], mode="bilinear",
                                        align_corners=False)

        p = self.lateral4(c4)
        p = up_add(p, self.lateral3(c3))
        p = up_add(p, self.lateral2(c2))
        p = up_add(p, self.lateral1(c1))
        p = F.relu(self.smooth_bn(self.smooth(p)))
        x = F.interpolate(self.head(p).float(), size=(height, width), mode="bilinear",
                          align_corners=True)
        if self.normalize:
            x = F.normalize(x, p=2, dim=1)
        return x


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


def ntxent_loss(descriptors, matches, pool, temperature=0.07):
    """Mean over pairs of cross entropy over [true match, pool pixels] (bench_model.cc twin)."""
    dim, height, width = descriptors.shape[1:]
    pixels = height * width
    total = descriptors.new_zeros(())
    pairs = descriptors.shape[0] // 2
    for p in range(pairs):
        flat_a = descriptors[2 * p].reshape(dim, pixels)
        flat_b = descriptors[2 * p + 1].reshape(dim, pixels)
        a = flat_a.index_select(1, torch.randint(pixels, (matches,))).t()
        b = flat_b.index_select(1, torch.randint(pixels, (matches,))).t()
        negatives = flat_b.index_select(1, torch.randint(pixels, (pool,)))
        logits = torch.cat([(a * b).sum(1, keepdim=True), a.mm(negatives)], 1) / temperature
        total = total + F.cross_entropy(logits, torch.zeros(matches, dtype=torch.long))
    return total / pairs


def build(args):
    if args.decoder == "fpn":
        return FpnReference(args.backbone, args.dim)
    return import_weights.DescriptorNetReference(args.backbone, args.dim)


def time_variant(args, precision):
    torch.manual_seed(args.seed)
    net = build(args)
    bf16 = precision == "bf16"
    if bf16:
        net = net.to(memory_format=torch.channels_last)
    autocast = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if bf16 else (
        contextlib.nullcontext)
    rgb = torch.randint(0, 256, (args.batch, args.height, args.width, 3), dtype=torch.uint8)
    train = args.mode == "train"
    net.train(train)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-4, weight_decay=1e-4) if train else None
    elapsed = 0.0
    cpu = 0.0
    loss = torch.zeros(())
    for step in range(args.warmup + args.steps):
        start = time.perf_counter()
        cpu_start = time.process_time()
        if train:
            optimizer.zero_grad()
            images = net.normalize_images(rgb)
            if bf16:
                images = images.contiguous(memory_format=torch.channels_last)
            with autocast():
                descriptors = net(images)
            descriptors = descriptors.float()
            if args.loss == "ntxent":
                loss = ntxent_loss(descriptors, args.matches, args.non_matches)
            else:
                loss = contrastive_loss(descriptors, args.matches, args.non_matches)
            loss.backward()
            optimizer.step()
        else:
            with torch.inference_mode():
                images = net.normalize_images(rgb)
                if bf16:
                    images = images.contiguous(memory_format=torch.channels_last)
                with autocast():
                    descriptors = net(images)
                # Like DescriptorModel::Compute: H x W x D float32 in host memory.
                descriptors[0].float().permute(1, 2, 0).contiguous()
        if step >= args.warmup:
            elapsed += time.perf_counter() - start
            cpu += time.process_time() - cpu_start
    return elapsed / args.steps, cpu / args.steps, float(loss)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--name", default="r34_640")
    parser.add_argument("--mode", choices=("train", "infer"), default="train")
    parser.add_argument("--backbone", default="resnet34")
    parser.add_argument("--decoder", choices=("dilated8", "fpn"), default="dilated8")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--loss", choices=("contrastive", "ntxent"), default="contrastive")
    parser.add_argument("--precisions", default="fp32,bf16")
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dim", type=int, default=3)
    parser.add_argument("--matches", type=int, default=5000)
    parser.add_argument("--non-matches", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    for precision in args.precisions.split(","):
        seconds, cpu_seconds, loss = time_variant(args, precision)
        print(f"PYTORCH_STEP name={args.name} precision={precision} s_per_step={seconds:.4f} "
              f"cpu_s_per_step={cpu_seconds:.4f} loss={loss:.4f}", flush=True)


if __name__ == "__main__":
    main()
