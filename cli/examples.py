"""Example epilogs of the commands, in one place (shown at the end of `samllm COMMAND --help`).

Kept apart from the command modules so examples can be read and kept true together; a command that sets its
own epilog keeps it. tests/cli/test_help.py checks every command has one naming itself.
"""

from __future__ import annotations

import click

EXAMPLES: dict[str, str] = {
    "convert": """
  samllm convert sample out/                       # the embedded sample: out/01/, out/01.mcap, out/02...
  samllm convert data/highD out/ --recordings 1-10 --to parquet
  samllm convert drive.bag out/ --topic /carla/objects --rate 10
  samllm convert rosbag2_drive/ out/ --lanes lanes.yaml --fixed-frame map
  samllm convert drive_0.db3 drive_1.db3 out/ --recording-id drive   # a split bag as one recording
  samllm convert drive.mcap out/ --topic '/perception/*' --exclude-topic /tf
""",
    "dataset": """
  samllm dataset out/ ds/                          # every converted recording under out/
  samllm dataset sample ds/ --lc-offsets 0,0.5,1 --seed 1
  samllm dataset out/ ds/ --tokenizer ~/.cache/samllm/models/smollm2-135m-instruct --fit-report
""",
    "evaluate": """
  samllm evaluate replay/*_llm.mcap replay/*_cv.mcap --out eval/
  samllm evaluate llm.parquet --against ds/ --fail-under acc=0.9,lat4=0.6
  samllm evaluate replay/01_llm.mcap --json | jq .[0].overall_accuracy
""",
    "export lcllm": """
  samllm export lcllm ds/ lcllm_test.json --split test
""",
    "finetune": """
  samllm finetune ds/ adapters/my-sam --format sam --epochs 2 --threads 2
  samllm finetune ds/ adapters/my-sam --resume          # continue from the newest checkpoint
  samllm finetune ds/ adapters/stage2 --init-adapter adapters/my-sam --lr 2e-4
""",
    "info": """
  samllm info out/01.mcap --check
  samllm info out/01/ --json
""",
    "predict": """
  samllm predict ds/ --predictor llm --out llm.parquet --limit 20
  samllm predict ds/ --predictor mlp --out mlp.parquet --save-mlp mlp.safetensors
  samllm evaluate llm.parquet --against ds/
""",
    "replay": """
  samllm replay out/01.mcap replay/01_llm.mcap --limit 40
  samllm replay out/01.mcap replay/01_cv.mcap --predictor cv --json
  samllm replay out/01/ stream.mcap --mode stream --every 1 --predictor ca
""",
    "schema": """
  samllm schema                                    # the unified schema as JSON
  samllm schema --markdown > schemas/README.md
""",
    "simulate": """
  samllm simulate sim/ --recording-id 1 --minutes 6 --seed 1 --gzip
  samllm simulate sim/ --recording-id 3 --varied --seed 7
""",
    "stats": """
  samllm stats sample
  samllm stats data/highD --recordings 1-3 --json
""",
    "layout": """
  samllm layout > samllm.json                      # then Foxglove: Layouts > Import from file
  samllm layout --out samllm.json
""",
}


def add_epilog(path: str, cmd: click.Command) -> click.Command:
    """Give `cmd` (named `path`, e.g. "export lcllm") its example epilog unless it has one already."""
    if not cmd.epilog and path in EXAMPLES:
        cmd.epilog = "\b\nExamples:" + EXAMPLES[path].rstrip() + "\n"
    if isinstance(cmd, click.Group):
        for name, sub in cmd.commands.items():
            add_epilog(f"{path} {name}", sub)
    return cmd
