"""ropedyn.training"""
