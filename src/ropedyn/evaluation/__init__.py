"""ropedyn.evaluation"""
