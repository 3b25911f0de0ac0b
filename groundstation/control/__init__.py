"""Pure numerics of the axis controllers: models, sets, designs, control laws.

Nothing in this package does I/O: no cflib, mcap or rerun imports, no printing,
no sleeping.
"""
