"""The networked link: trainer and trainee on two computers (packets, a channel model,
couplings that stay stable under delay, one side's simulation, lockstep and UDP runs)."""
