"""Training of the bundled encoder, outside the installed package.

``families``: the attributed shapes it is trained on; ``train_bundled``: the training script.
"""
