# accelerate launch --config_file configs/accelerate/ddp.yaml -m hiwe.cli train pointvlm ...
# Plain data parallel (each GPU holds the whole model): LoRA on a 7B model fits 1 x 80 GB per process.
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
machine_rank: 0
main_training_function: main
mixed_precision: bf16
num_machines: 1
num_processes: 8
rdzv_backend: static
same_network: true
use_cpu: false
