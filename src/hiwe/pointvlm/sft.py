"""``hiwe train pointvlm``: supervised fine-tuning of a Qwen2-VL / Qwen2.5-VL / Qwen3-VL checkpoint on a mixture.

What is trained (the paper's recipe): the vision encoder stays frozen except its MLP projector (the ``merger``,
``--train_projector``); the language model is trained in full (``--tuning full``) or through LoRA adapters on its
attention projections (``--tuning lora``, peft); the tokenizer is never changed. The loss is on answer tokens only
(:mod:`hiwe.pointvlm.batches`). bf16 where a GPU is (``--precision auto``), gradient checkpointing, AdamW with the
projector on its own learning rate, warm-up then cosine decay (or a constant rate, ``--schedule constant``).

Multi-GPU: the loop runs under ``accelerate`` (``accelerate launch --config_file configs/accelerate/zero2.yaml -m
hiwe.cli train pointvlm ...``; ZeRO-2 and ZeRO-3 DeepSpeed configs ship in ``configs/``); on one device or the CPU
it runs as it is. Records are given out in a seeded permutation per epoch, process ``r`` of ``n`` taking every
n-th batch.

Resumable: every ``save_every`` optimizer steps (and at the end) ``output_dir/checkpoint-last/`` holds the
accelerate state (weights, optimizer, scheduler, random states) and ``trainer_state.json`` (step, epoch, the
position in the epoch's permutation, history). A run started again with the same ``output_dir`` continues from it
with the same data order (``--resume``). ``--stop_after N`` ends a leg after N steps, as a killed run would.

Evaluation: every ``eval_every`` steps, point accuracy on up to ``eval_samples`` records of ``--eval_data`` (a
mixture whose records carry masks: ``hiwe``, ``roborefit`` or ``where2place`` sources), generated and parsed
exactly as the ``qwen`` pointer does.

Output: ``output_dir/model/`` is a complete checkpoint (LoRA merged into the weights; with ``--save_adapter`` the
adapter in ``output_dir/adapter/`` too), tokenizer and image processor with the mixture's pixel bounds, that loads
with ``--pointer.backend qwen --pointer.qwen.model OUTPUT_DIR/model``; ``history.jsonl``, ``report.json``.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hiwe.errors import ConfigError


@dataclass(frozen=True)
class TrainPointVLMConfig:
    """``hiwe train pointvlm``: fine-tune a local Qwen-VL checkpoint on a built mixture."""

    model: str = ""
    """the base checkpoint directory (a Qwen2-VL / Qwen2.5-VL / Qwen3-VL; nothing is downloaded)"""
    data: str = ""
    """a mixture directory (hiwe data build-mixture) rendered for this model's family"""
    output_dir: str = "outputs/pointvlm"
    """checkpoints, the final model, history and report"""
    eval_data: str = ""
    """a mixture whose records carry masks (point accuracy every eval_every steps); '' = none"""
    tuning: Literal["lora", "full"] = "lora"
    """lora (adapters on the language model's attention) or full (every language-model weight)"""
    train_projector: bool = True
    """train the vision-language projector (the merger); the rest of the vision encoder stays frozen"""
    lora_r: int = 64
    """LoRA rank"""
    lora_alpha: int = 128
    """LoRA alpha"""
    lora_dropout: float = 0.05
    """LoRA dropout"""
    lora_targets: tuple[str, ...] = ("q_proj", "k_proj", "v_proj", "o_proj")
    """language-model modules that get adapters"""
    lr: float = 2e-4
    """learning rate of the language model (or its adapters)"""
    projector_lr: float = 2e-5
    """learning rate of the projector"""
    weight_decay: float = 0.0
    """AdamW weight decay"""
    warmup: float = 0.03
    """warm-up, as a fraction of the steps"""
    schedule: Literal["cosine", "constant"] = "cosine"
    """learning rate after the warm-up: cosine decay to 0, or constant"""
    epochs: float = 1.0
    """passes over the mixture (steps = ceil(epochs * records / (batch * grad_accum * processes)))"""
    max_steps: int = 0
    """optimizer steps (0: from epochs)"""
    batch: int = 1
    """records per device per micro-batch"""
    grad_accum: int = 8
    """micro-batches per optimizer step"""
    max_length: int = 2048
    """longest sequence, tokens (longer records are skipped and counted)"""
    precision: Literal["auto", "bf16", "fp32"] = "auto"
    """auto: bf16 on a GPU, fp32 on the CPU"""
    gradient_checkpointing: bool = True
    """recompute activations in the backward pass (less memory)"""
    save_every: int = 500
    """optimizer steps between checkpoints"""
    eval_every: int = 500
    """optimizer steps between evaluations"""
    eval_samples: int = 200
    """records of eval_data scored at each evaluation"""
    n_points: int = 5
    """points asked for per object when evaluating"""
    seed: int = 0
    """seed of the data order, LoRA initialisation and dropout"""
    resume: bool = True
    """continue from output_dir/checkpoint-last when it is there"""
    stop_after: int = 0
    """end this leg after this many optimizer steps (0: run to the end); the checkpoint is saved"""
    save_adapter: bool = False
    """also write the LoRA adapter (output_dir/adapter) beside the merged model"""
    progress: bool = True
    """show a progress bar"""

    def __post_init__(self) -> None:
        if not self.model or not self.data:
            raise ConfigError("--model (a local Qwen-VL checkpoint) and --data (a mixture directory) are required")
        for name in ("batch", "grad_accum", "max_length", "save_every", "eval_every", "eval_samples", "lora_r",
                     "n_points"):
            if getattr(self, name) < 1:
                raise ConfigError(f"--{name} must be >= 1, got {getattr(self, name)}")
        if not (self.lr > 0 and self.projector_lr > 0 and self.epochs > 0 and 0 <= self.warmup < 1
                and self.max_steps >= 0 and self.stop_after >= 0 and 0 <= self.lora_dropout < 1):
            raise ConfigError("--lr, --projector_lr, --epochs must be > 0; --warmup and --lora_dropout in [0, 1); "
                              "--max_steps, --stop_after >= 0")


def _modules(model):
    """(vision tower, projector) of a Qwen-VL model (transformers 5: ``model.model.visual``, its ``merger``)."""
    visual = getattr(getattr(model, "model", model), "visual", None)
    if visual is None or not hasattr(visual, "merger"):
        raise ConfigError(f"{type(model).__name__} has no model.visual.merger: not a Qwen-VL model this trainer "
                          "knows")
    return visual, visual.merger


def prepare_model(model, cfg: TrainPointVLMConfig):
    """Freeze the vision tower (all but the projector when ``train_projector``), wrap the language model in LoRA
    adapters or leave it all trainable; returns the model to train (a peft model for LoRA)."""
    visual, merger = _modules(model)
    for p in model.parameters():
        p.requires_grad_(True)
    for p in visual.parameters():
        p.requires_grad_(False)
    for p in merger.parameters():
        p.requires_grad_(cfg.train_projector)
    if cfg.tuning == "full":
        return model
    from hiwe.deps import require

    peft = require("peft", "vlm")
    targets = "|".join(cfg.lora_targets)
    lora = peft.LoraConfig(r=cfg.lora_r, lora_alpha=cfg.lora_alpha, lora_dropout=cfg.lora_dropout,
                           target_modules=rf".*language_model.*\.({targets})$",
                           modules_to_save=["merger"] if cfg.train_projector else None)
    return peft.get_peft_model(model, lora)


def _state(out: Path) -> dict | None:
    file = out / "checkpoint-last" / "trainer_state.json"
    return json.loads(file.read_text()) if file.is_file() else None


def train_pointvlm(cfg: TrainPointVLMConfig, *, command: str = "") -> dict:
    """Train (or resume) as ``cfg`` says; returns the report (also in ``output_dir/report.json``).

    Raises:
        ConfigError: no such checkpoint or mixture, a mixture rendered for another family, a checkpoint-last of
            another run (other data or base model).
    """
    import torch
    import transformers
    from accelerate import Accelerator
    from accelerate.utils import set_seed
    from tqdm import tqdm
    from transformers.models.qwen2_vl import Qwen2VLImageProcessorPil

    from hiwe.perception.qwen import FAMILIES, set_pixel_bounds
    from hiwe.pointvlm.batches import Encoder, answer_loss, collate
    from hiwe.pointvlm.evaluate import evaluate_records
    from hiwe.pointvlm.mixture import read_mixture

    base = Path(cfg.model).expanduser()
    if not (base / "config.json").is_file():
        raise ConfigError(f"--model {cfg.model}: not a local checkpoint directory (no config.json)")
    records, manifest = read_mixture(cfg.data)
    target = manifest["recipe_resolved"]["target"]
    config = transformers.AutoConfig.from_pretrained(base, local_files_only=True)
    if config.model_type not in FAMILIES:
        raise ConfigError(f"--model {base} is a {config.model_type!r} model; supported: {', '.join(FAMILIES)}")
    if target["family"] != config.model_type:
        raise ConfigError(f"--data {cfg.data} was rendered for {target['family']} (its answer coordinates), the "
                          f"model is {config.model_type}: rebuild the mixture with --family {config.model_type}")
    eval_records = read_mixture(cfg.eval_data)[0] if cfg.eval_data else []
    eval_records = [r for r in eval_records if r.get("masks")][: cfg.eval_samples]
    if cfg.eval_data and not eval_records:
        raise ConfigError(f"--eval_data {cfg.eval_data} holds no record with masks (use hiwe, roborefit or "
                          "where2place sources)")
    out = Path(cfg.output_dir)
    state = _state(out) if cfg.resume else None
    identity = {"data_shards": [s["sha256"] for s in manifest["shards"]], "model": str(base.resolve())}
    if state is not None and state["identity"] != identity:
        raise ConfigError(f"{out}/checkpoint-last belongs to another run (other data or base model); use another "
                          "--output_dir or --resume False")
    gpu = torch.cuda.is_available()
    bf16 = cfg.precision == "bf16" or (cfg.precision == "auto" and gpu)
    accelerator = Accelerator(gradient_accumulation_steps=cfg.grad_accum, mixed_precision="bf16" if bf16 else "no",
                              cpu=not gpu)
    set_seed(cfg.seed)
    cls = getattr(transformers, FAMILIES[config.model_type][0])
    model = cls.from_pretrained(base, local_files_only=True, dtype=torch.float32)
    tokenizer = transformers.AutoTokenizer.from_pretrained(base, local_files_only=True)
    processor = Qwen2VLImageProcessorPil.from_pretrained(base, local_files_only=True)
    set_pixel_bounds(processor, target["min_pixels"], target["max_pixels"])
    if cfg.gradient_checkpointing:
        model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
        model.enable_input_require_grads()
    model = prepare_model(model, cfg)
    _, merger = _modules(model.get_base_model() if cfg.tuning == "lora" else model)
    projector = {id(p) for p in merger.parameters()}
    trainable = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    groups = [{"params": [p for n, p in trainable if id(p) not in projector and "merger" not in n], "lr": cfg.lr},
              {"params": [p for n, p in trainable if id(p) in projector or "merger" in n], "lr": cfg.projector_lr}]
    opt = torch.optim.AdamW([g for g in groups if g["params"]], weight_decay=cfg.weight_decay)
    world = accelerator.num_processes
    per_step = cfg.batch * cfg.grad_accum * world
    steps = cfg.max_steps or max(1, math.ceil(cfg.epochs * len(records) / per_step))
    if cfg.schedule == "cosine":
        sched = transformers.get_cosine_schedule_with_warmup(opt, int(cfg.warmup * steps), steps)
    else:
        sched = transformers.get_constant_schedule_with_warmup(opt, int(cfg.warmup * steps))
    if accelerator.state.deepspeed_plugin is not None:  # no DataLoader is prepared: DeepSpeed is told the batch
        accelerator.state.deepspeed_plugin.deepspeed_config["train_micro_batch_size_per_gpu"] = cfg.batch
    model, opt, sched = accelerator.prepare(model, opt, sched)
    encoder = Encoder(tokenizer, processor, FAMILIES[config.model_type][2], cfg.max_length)
    pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else tokenizer.eos_token_id
    step, epoch, cursor, history, skipped, spent = 0, 0, 0, [], 0, 0.0
    if state is not None:
        accelerator.load_state(str(out / "checkpoint-last"))
        step, epoch, cursor = state["step"], state["epoch"], state["cursor"]
        history, skipped, spent = state["history"], state["skipped"], state["wall_s"]
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def order(ep: int) -> np.ndarray:
        return np.random.default_rng([cfg.seed, ep]).permutation(len(records))

    def micro_batches():  # (epoch, cursor after it, this process's records)
        nonlocal epoch, cursor
        while True:
            perm = order(epoch)
            while cursor + cfg.batch * world <= len(perm):
                chunk = perm[cursor:cursor + cfg.batch * world]
                cursor += cfg.batch * world
                yield [records[int(i)] for i in chunk[accelerator.process_index::world]]
            epoch, cursor = epoch + 1, 0

    def save() -> None:
        tmp = out / "checkpoint-tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        accelerator.save_state(str(tmp))
        if accelerator.is_main_process:
            (tmp / "trainer_state.json").write_text(json.dumps(
                {"step": step, "epoch": epoch, "cursor": cursor, "history": history, "skipped": skipped,
                 "wall_s": spent + time.perf_counter() - t0, "identity": identity, "commands": commands}))
            shutil.rmtree(out / "checkpoint-last", ignore_errors=True)
            tmp.rename(out / "checkpoint-last")
        accelerator.wait_for_everyone()

    def score() -> dict:
        unwrapped = accelerator.unwrap_model(model)
        unwrapped.eval()
        result = evaluate_records(unwrapped, tokenizer, processor, config.model_type, eval_records,
                                  n_points=cfg.n_points, device=str(accelerator.device))
        unwrapped.train()
        return result

    commands = [*(state or {}).get("commands", []), command]
    stream = micro_batches()
    bar = tqdm(total=steps, initial=step, desc="train pointvlm", disable=not cfg.progress or not
               accelerator.is_main_process, unit="step")
    leg, last_eval = 0, None
    model.train()
    while step < steps and not (cfg.stop_after and leg >= cfg.stop_after):
        losses = []
        for _ in range(cfg.grad_accum):
            examples = [e for e in (encoder.encode(r) for r in next(stream)) if e is not None]
            skipped += cfg.batch - len(examples)
            if not examples:
                continue
            batch = {k: v.to(accelerator.device) if hasattr(v, "to") else v for k, v in collate(examples, pad).items()}
            with accelerator.accumulate(model):
                loss = answer_loss(model, batch)
                accelerator.backward(loss)
                opt.step()
                sched.step()
                opt.zero_grad()
            losses.append(float(loss.detach()))
        step, leg = step + 1, leg + 1
        bar.update(1)
        history.append({"step": step, "loss": float(np.mean(losses)) if losses else None,
                        "lr": float(sched.get_last_lr()[0]), "epoch": epoch, "cursor": cursor})
        if eval_records and (step % cfg.eval_every == 0 or step == steps):
            last_eval = score()
            history.append({"step": step, "eval_point_accuracy": last_eval["point_accuracy"]})
            bar.write(f"step {step}: eval point accuracy {last_eval['point_accuracy']:.3f}")
        if step % cfg.save_every == 0 or step == steps or (cfg.stop_after and leg >= cfg.stop_after):
            save()
    bar.close()
    with open(out / "history.jsonl", "w") as f:
        f.writelines(json.dumps(h) + "\n" for h in history)
    report = {"steps": step, "of": steps, "finished": step >= steps, "skipped_too_long": skipped,
              "records": len(records), "config": asdict(cfg), "commands": commands,
              "mixture": {"dir": str(cfg.data), "recipe": manifest["recipe"], "target": target},
              "wall_s": round(spent + time.perf_counter() - t0, 1),
              "loss_first": next((h["loss"] for h in history if h.get("loss") is not None), None),
              "loss_last": next((h["loss"] for h in reversed(history) if h.get("loss") is not None), None)}
    if step >= steps and accelerator.is_main_process:
        from hiwe.pointvlm.export import export_model

        report["model_dir"] = str(export_model(accelerator.unwrap_model(model), tokenizer, processor, out,
                                               lora=cfg.tuning == "lora", save_adapter=cfg.save_adapter))
        if eval_records:
            report["eval"] = last_eval if last_eval is not None else score()
    (out / "report.json").write_text(json.dumps(report, indent=2, default=str))
    return report
