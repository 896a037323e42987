# accelerate launch --config_file configs/accelerate/zero3.yaml -m hiwe.cli train pointvlm ... --tuning full
# DeepSpeed ZeRO stage 3 (parameters sharded too: full fine-tuning of a 7B model on 8 x 80 GB), bf16.
# Needs the multigpu extra (pip install -e '.[vlm,train,multigpu]'). Set num_processes to your GPU count.
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  deepspeed_config_file: configs/deepspeed/zero3.json
  zero3_init_flag: true
  zero3_save_16bit_model: true
machine_rank: 0
main_training_function: main
num_machines: 1
num_processes: 8
rdzv_backend: static
same_network: true
use_cpu: false
