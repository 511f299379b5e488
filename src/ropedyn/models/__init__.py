"""ropedyn.models"""
