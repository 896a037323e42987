# accelerate launch --config_file configs/accelerate/zero2.yaml -m hiwe.cli train pointvlm ...
# DeepSpeed ZeRO stage 2 (optimizer state and gradients sharded), bf16, on every GPU of one machine.
# Needs the multigpu extra (pip install -e '.[vlm,train,multigpu]'). Set num_processes to your GPU count.
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  deepspeed_config_file: configs/deepspeed/zero2.json
  zero3_init_flag: false
machine_rank: 0
main_training_function: main
num_machines: 1
num_processes: 8
rdzv_backend: static
same_network: true
use_cpu: false
