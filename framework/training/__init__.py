"""labelprop.training"""
