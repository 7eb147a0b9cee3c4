use_swap_guard: [true]
swap_guard.margin: [0.2, 0.3, 0.5]
