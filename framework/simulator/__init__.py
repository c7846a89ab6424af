"""labelprop.simulator"""
