#!/usr/bin/python3
"""Converts a released M3VSNet checkpoint to a state dict that m3vs loads.

The release saves torch.save({'epoch', 'model': state_dict, 'optimizer': ...}) from a DataParallel
model, so keys look like 'module.feature.conv0.conv.weight'. m3vs reads a zip-format pickle of a
plain dict {name: tensor} (torch::pickle_load); this script writes exactly that, with the
'module.' prefix stripped.

usage: /usr/bin/python3 tools/export_release_state_dict.py model_000008.ckpt out.pt
Needs Debian's python3-torch (or any PyTorch >= 1.6).
"""
import argparse
import sys

import torch


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    parser.add_argument("checkpoint", help="released .ckpt (or a plain state dict)")
    parser.add_argument("output", help="output .pt: a plain dict of tensors")
    args = parser.parse_args()

    ckpt = torch.load(args.checkpoint, map_location="cpu")
    state = ckpt.get("model", ckpt) if isinstance(ckpt, dict) else None
    if not isinstance(state, dict):
        sys.exit("error: %s holds no state dict ('model' entry or a dict of tensors)" % args.checkpoint)
    out = {}
    for key, value in state.items():
        if not torch.is_tensor(value):
            sys.exit("error: entry %r is not a tensor" % key)
        name = key[len("module."):] if key.startswith("module.") else key
        out[name] = value.detach().cpu().contiguous()
    # _use_new_zipfile_serialization is the default since 1.6; pass it for clarity.
    torch.save(out, args.output, _use_new_zipfile_serialization=True)
    print("wrote %d tensors to %s" % (len(out), args.output))


if __name__ == "__main__":
    main()
