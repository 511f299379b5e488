"""Scale-out: simulation shards as Ray tasks (`ray_cluster`), training with PyTorch
DistributedDataParallel (`torch_ddp`), and grids of train + evaluate jobs (`jobs`).

Ray is an optional extra (`pip install "ropedyn[distributed]"`); nothing here imports it
until it is asked for."""
