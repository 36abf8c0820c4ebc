"""Shipped stack configurations: the paper's scenarios, HIL bridge stacks, Foxglove layouts."""
