#!/usr/bin/python3
"""Converts ResNet weights into the weight file the C++ DescriptorModel loads.

Run with Debian's interpreter (it sees python3-torch / python3-torchvision):

  /usr/bin/python3 scripts/import_weights.py resnet34-b627a593.pth model.pt --descriptor-dim 3
  /usr/bin/python3 scripts/import_weights.py original_don_checkpoint.pth model.pt

Inputs (the kind is detected from the keys; --source forces it):
  torchvision  a torchvision ResNet-18/34 state dict (e.g. the ImageNet weights). Its `fc` layer
               is dropped; the 1x1 head 512 -> D is initialised N(0, 0.01), bias 0 (--seed).
  don          a checkpoint of the original pytorch-dense-correspondence implementation: keys
               `_fcn.resnet34_8s.*` (or `_fcn.resnet18_8s.*`), torchvision's ResNet names, with
               `fc` a 1x1 convolution to D. D is read from it. Old checkpoints without BatchNorm
               `num_batches_tracked` get zeros. A `module.` (DataParallel) prefix is stripped.

Output ("don.descriptor_net" version 1, documented in core/model/descriptor_net.h): torch.save
(zip format) of a plain dict {format, version, backbone, dilation, descriptor_dim,
normalize_descriptors, image_mean, image_std, state_dict}; the state dict uses torchvision's
names with the head under `head.`. C++ reads it with torch::pickle_load.

Verification: --check-image IMAGE.u8 --check-size WxH --check-output OUT.f32 runs this script's
PyTorch reference of the network (eval mode) on a raw H x W x 3 uint8 RGB image and writes the
H x W x D float32 descriptor image raw (row-major, little endian), to compare with C++.

The reference network (DescriptorNetReference) is also used by bench/pytorch_step_reference.py.
"""

import argparse
import re
import sys

import torch
import torch.nn.functional as F
import torchvision

FORMAT_NAME = "don.descriptor_net"
FORMAT_VERSION = 1
IMAGE_MEAN = [0.5573, 0.3742, 0.3702]
IMAGE_STD = [0.2434, 0.2987, 0.3188]
BLOCKS = {"resnet18": [2, 2, 2, 2], "resnet34": [3, 4, 6, 3]}


class DescriptorNetReference(torch.nn.Module):
    """PyTorch twin of core/model/descriptor_net.cc (same parameter names, same math)."""

    def __init__(self, backbone="resnet34", descriptor_dim=3, dilation="every_block",
                 normalize_descriptors=False, image_mean=IMAGE_MEAN, image_std=IMAGE_STD):
        super().__init__()
        if backbone not in BLOCKS:
            raise ValueError(f"unknown backbone {backbone!r} (expected resnet18 or resnet34)")
        if dilation not in ("every_block", "torchvision"):
            raise ValueError(f"unknown dilation {dilation!r}")
        resnet = getattr(torchvision.models, backbone)()
        # Output stride 8: layer3/layer4 stride 1 with dilation 2/4 (torchvision's BasicBlock
        # refuses dilation at construction, so the convolutions are changed in place).
        for name, new_dilation, previous_dilation in (("layer3", 2, 1), ("layer4", 4, 2)):
            for index, block in enumerate(getattr(resnet, name)):
                d = new_dilation
                if index == 0 and dilation == "torchvision":
                    d = previous_dilation
                for conv in (block.conv1, block.conv2):
                    conv.dilation = (d, d)
                    conv.padding = (d, d)
                if index == 0:
                    block.conv1.stride = (1, 1)
                    block.downsample[0].stride = (1, 1)
        self.conv1, self.bn1 = resnet.conv1, resnet.bn1
        self.layer1, self.layer2 = resnet.layer1, resnet.layer2
        self.layer3, self.layer4 = resnet.layer3, resnet.layer4
        self.head = torch.nn.Conv2d(512, descriptor_dim, kernel_size=1)
        torch.nn.init.normal_(self.head.weight, 0.0, 0.01)
        torch.nn.init.zeros_(self.head.bias)
        self.config = dict(backbone=backbone, dilation=dilation, descriptor_dim=descriptor_dim,
                           normalize_descriptors=normalize_descriptors,
                           image_mean=list(image_mean), image_std=list(image_std))
        self.register_buffer("_mean", torch.tensor(image_mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(image_std).view(1, 3, 1, 1), persistent=False)

    def normalize_images(self, rgb_uint8_nhwc):
        return (rgb_uint8_nhwc.permute(0, 3, 1, 2).float() / 255.0 - self._mean) / self._std

    def forward(self, images):
        height, width = images.shape[2:]
        x = F.relu(self.bn1(self.conv1(images)))
        x = F.max_pool2d(x, kernel_size=3, stride=2, padding=1)
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        x = F.interpolate(self.head(x), size=(height, width), mode="bilinear", align_corners=True)
        if self.config["normalize_descriptors"]:
            x = F.normalize(x, p=2, dim=1)
        return x


def _read_checkpoint(path):
    data = torch.load(path, map_location="cpu")
    for wrapper in ("state_dict", "model_state_dict", "model"):
        if isinstance(data, dict) and wrapper in data and isinstance(data[wrapper], dict):
            data = data[wrapper]
    if not isinstance(data, dict):
        raise SystemExit(f"{path}: expected a state dict, found {type(data).__name__}")
    state = {}
    for key, value in data.items():
        if key.startswith("module."):
            key = key[len("module."):]
        if torch.is_tensor(value):
            state[key] = value
    return state


def _detect_source(state):
    if any(k.startswith("_fcn.") for k in state):
        return "don"
    if "conv1.weight" in state and "layer1.0.conv1.weight" in state:
        return "torchvision"
    raise SystemExit("cannot tell the checkpoint kind: no `_fcn.` keys and no torchvision "
                     "ResNet keys (conv1.weight, layer1.0.conv1.weight); first keys: "
                     + ", ".join(list(state)[:5]))


def _detect_backbone(state):
    if any(".conv3." in k for k in state):
        raise SystemExit("the checkpoint has Bottleneck blocks (conv3): ResNet-50 and deeper are "
                         "not supported, only resnet18 / resnet34")
    counts = []
    for layer in range(1, 5):
        indices = {int(m.group(1)) for k in state
                   for m in [re.match(rf"layer{layer}\.(\d+)\.", k)] if m}
        counts.append(len(indices))
    for name, blocks in BLOCKS.items():
        if counts == blocks:
            return name
    raise SystemExit(f"blocks per layer {counts} match neither resnet18 {BLOCKS['resnet18']} "
                     f"nor resnet34 {BLOCKS['resnet34']}")


def convert(state, source, backbone=None, descriptor_dim=None, dilation="every_block",
            normalize_descriptors=False, seed=0):
    """Returns (converted state dict, config dict) for the C++ model."""
    if source == "don":
        prefixes = {m.group(0) for k in state
                    for m in [re.match(r"_fcn\.[A-Za-z0-9_]+?\.", k)] if m}
        if len(prefixes) != 1:
            raise SystemExit(f"expected one `_fcn.<name>.` prefix, found {sorted(prefixes)}")
        prefix = prefixes.pop()
        ignored = [k for k in state if not k.startswith(prefix)]
        if ignored:
            print(f"import_weights: ignoring {len(ignored)} non-network keys: {ignored[:5]}",
                  file=sys.stderr)
        state = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
        if "fc.weight" not in state or state["fc.weight"].dim() != 4:
            raise SystemExit("original checkpoint has no 1x1 convolution head `fc.weight`")
        head_dim = state["fc.weight"].shape[0]
        if descriptor_dim is not None and descriptor_dim != head_dim:
            raise SystemExit(f"--descriptor-dim {descriptor_dim} but the checkpoint's head has "
                             f"D = {head_dim}")
        descriptor_dim = head_dim
        state["head.weight"] = state.pop("fc.weight")
        state["head.bias"] = state.pop("fc.bias")
    else:
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        descriptor_dim = 3 if descriptor_dim is None else descriptor_dim
        generator = torch.Generator().manual_seed(seed)
        state["head.weight"] = torch.randn(descriptor_dim, 512, 1, 1, generator=generator) * 0.01
        state["head.bias"] = torch.zeros(descriptor_dim)
    detected = _detect_backbone(state)
    if backbone is not None and backbone != detected:
        raise SystemExit(f"--backbone {backbone} but the checkpoint is a {detected}")
    reference = DescriptorNetReference(detected, descriptor_dim, dilation, normalize_descriptors)
    expected = reference.state_dict()
    for key, value in expected.items():
        if key not in state and key.endswith("num_batches_tracked"):
            state[key] = torch.zeros_like(value)
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise SystemExit(f"checkpoint does not match {detected}: missing {missing[:10]}, "
                         f"unexpected {unexpected[:10]}")
    converted = {}
    for key, value in expected.items():
        if tuple(state[key].shape) != tuple(value.shape):
            raise SystemExit(f"{key}: shape {tuple(state[key].shape)}, {detected} expects "
                             f"{tuple(value.shape)}")
        converted[key] = state[key].detach().to(value.dtype).contiguous().clone()
    return converted, reference.config


def save_weight_file(path, state, config):
    torch.save(dict(format=FORMAT_NAME, version=FORMAT_VERSION, **config,
                    state_dict=dict(state)), path)


def load_weight_file(path):
    """The DescriptorNetReference (eval mode) stored in a weight file."""
    data = torch.load(path, map_location="cpu")
    if data.get("format") != FORMAT_NAME or data.get("version") != FORMAT_VERSION:
        raise SystemExit(f"{path} is not a {FORMAT_NAME} v{FORMAT_VERSION} file")
    net = DescriptorNetReference(data["backbone"], data["descriptor_dim"], data["dilation"],
                                 data["normalize_descriptors"], data["image_mean"],
                                 data["image_std"])
    net.load_state_dict(data["state_dict"])
    return net.eval()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("input", help="torchvision state dict or original DON checkpoint (.pth)")
    parser.add_argument("output", help="weight file for the C++ DescriptorModel")
    parser.add_argument("--source", choices=["auto", "torchvision", "don"], default="auto")
    parser.add_argument("--backbone", choices=sorted(BLOCKS), default=None,
                        help="expected backbone (default: detected from the keys)")
    parser.add_argument("--descriptor-dim", type=int, default=None,
                        help="D of the new head (torchvision input; default 3)")
    parser.add_argument("--dilation", choices=["every_block", "torchvision"],
                        default="every_block",
                        help="every_block: the original DON ResNet34-8s (default)")
    parser.add_argument("--normalize-descriptors", action="store_true")
    parser.add_argument("--seed", type=int, default=0, help="seed of the new head's init")
    parser.add_argument("--check-image", help="raw H x W x 3 uint8 RGB image to run in PyTorch")
    parser.add_argument("--check-size", help="WxH of --check-image")
    parser.add_argument("--check-output", help="raw H x W x D float32 output of the reference")
    args = parser.parse_args(argv)
    if args.check_image and not (args.check_size and args.check_output):
        parser.error("--check-image needs --check-size and --check-output")

    state = _read_checkpoint(args.input)
    source = _detect_source(state) if args.source == "auto" else args.source
    converted, config = convert(state, source, args.backbone, args.descriptor_dim, args.dilation,
                                args.normalize_descriptors, args.seed)
    save_weight_file(args.output, converted, config)
    print(f"import_weights: {args.input} ({source}, {config['backbone']}, "
          f"D={config['descriptor_dim']}) -> {args.output}")

    if args.check_image:
        width, height = (int(x) for x in args.check_size.lower().split("x"))
        with open(args.check_image, "rb") as f:
            pixels = torch.frombuffer(bytearray(f.read()), dtype=torch.uint8)
        if pixels.numel() != height * width * 3:
            raise SystemExit(f"{args.check_image}: {pixels.numel()} bytes, expected "
                             f"{height}x{width}x3")
        net = load_weight_file(args.output)
        with torch.no_grad():
            images = net.normalize_images(pixels.view(1, height, width, 3))
            descriptors = net(images)[0].permute(1, 2, 0).contiguous()
        with open(args.check_output, "wb") as f:
            f.write(descriptors.numpy().astype("<f4").tobytes())
    return 0


if __name__ == "__main__":
    sys.exit(main())
