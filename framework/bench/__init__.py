"""labelprop.bench"""
