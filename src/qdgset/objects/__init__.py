"""qdgset.objects"""
