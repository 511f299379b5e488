"""ropedyn.planning"""
