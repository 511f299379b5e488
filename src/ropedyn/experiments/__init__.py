"""ropedyn.experiments"""
