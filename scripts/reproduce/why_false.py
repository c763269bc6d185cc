#!/usr/bin/env python3
"""Why each false edge of a predicted map is false: the obstacles of the house's `layout.json` that the
straight walk between its two viewpoints meets, grown by the body's 0.1 m (square corners: the
ground truth's round body, `src/world/nav.rs`, clears some corners that this names). `graze` marks
an obstacle the walk misses itself and meets only within the body's 0.1 m. Walls are approximated
by 0.1 m slabs on the rooms' sides with the doorways cut out, per storey; objects by their
footprints, on their storey; the stairwell by its flight's rectangle on the storey above (its
railings are not in `layout.json`). A diagnostic for the mapper's false edges (issue 25), not a
measurement.

    python3 scripts/reproduce/why_false.py WORLD SCAN [RULE]
reads WORLD/SCAN.RULE.pairs.json (`map --decisions`, RULE default `ours`), WORLD/connectivity and
WORLD/SCAN/layout.json.
"""
import json, sys, math, os
B=0.1
def seg_hits_rect(a,b,r):
    # Liang-Barsky clip of segment against rect
    x0,y0,x1,y1=r
    dx,dy=b[0]-a[0],b[1]-a[1]
    t0,t1=0.0,1.0
    for p,q in ((-dx,a[0]-x0),(dx,x1-a[0]),(-dy,a[1]-y0),(dy,y1-a[1])):
        if p==0:
            if q<0: return False
        else:
            t=q/p
            if p<0: t0=max(t0,t)
            else: t1=min(t1,t)
            if t0>t1: return False
    return True
def walls(L, rooms):
    ws=[]  # thin rects
    doors=L['doors']
    for rm in rooms:
        r=rm['rect']
        sides=[('h',r['y0'],r['x0'],r['x1']),('h',r['y1'],r['x0'],r['x1']),('v',r['x0'],r['y0'],r['y1']),('v',r['x1'],r['y0'],r['y1'])]
        for kind,c,lo,hi in sides:
            gaps=[]
            for d in doors:
                if (kind=='v')==d['vertical_wall']:
                    dc=d['center']
                    if kind=='h' and abs(dc[1]-c)<1e-3: gaps.append((dc[0]-d['width']/2, dc[0]+d['width']/2))
                    if kind=='v' and abs(dc[0]-c)<1e-3: gaps.append((dc[1]-d['width']/2, dc[1]+d['width']/2))
            pieces=[(lo,hi)]
            for g0,g1 in gaps:
                np_=[]
                for p0,p1 in pieces:
                    if g1<=p0 or g0>=p1: np_.append((p0,p1)); continue
                    if g0>p0: np_.append((p0,g0))
                    if g1<p1: np_.append((g1,p1))
                pieces=np_
            for p0,p1 in pieces:
                if kind=='h': ws.append(('wall',(p0,c-0.05,p1,c+0.05)))
                else: ws.append(('wall',(c-0.05,p0,c+0.05,p1)))
    return ws
def obstacles(L):
    """The obstacles of each storey: walls (0.1 m slabs, doorways cut out), object footprints and
    the stairwell over each flight."""
    obst={0:walls(L,L['rooms'])}
    for k,u in enumerate(L.get('upper_storeys',[])): obst[k+1]=walls(L,u['rooms'])
    for o in L['objects']:
        f=o['footprint']; st=o.get('storey',0)
        if f is None: continue
        obst.setdefault(st,[]).append((o['class'],(f['x0'],f['y0'],f['x1'],f['y1'])))
    # The storey above a flight has no floor over it (the stairwell).
    for f in L.get('stairs',[]):
        r=f['rect']
        obst.setdefault(f['from']+1,[]).append(('stairwell',(r['x0'],r['y0'],r['x1'],r['y1'])))
    return obst
def meets(L, truth, obst, a, b):
    """What the walk from viewpoint a to b meets: obstacle names, `(graze)` where only the body does."""
    ids=[v['image_id'] for v in truth]
    vst=L.get('viewpoint_storeys',{})
    pos=[(v['pose'][3],v['pose'][7]) for v in truth]
    sa,sb=vst.get(ids[a],0),vst.get(ids[b],0)
    hits=[]
    for st in {sa,sb}:
        for name,r in obst.get(st,[]):
            # A climb between storeys passes over the stairwell on its way up the flight.
            if name=='stairwell' and sa!=sb: continue
            rr=(r[0]-B,r[1]-B,r[2]+B,r[3]+B)
            if seg_hits_rect(pos[a],pos[b],rr):
                # how deep: does it hit the uninflated rect?
                core=seg_hits_rect(pos[a],pos[b],r)
                hits.append(f"{name}{'' if core else '(graze)'}")
    return (sa,sb),hits
def main():
    w, s = sys.argv[1], sys.argv[2]
    rule = sys.argv[3] if len(sys.argv) > 3 else 'ours'
    L=json.load(open(f'{w}/{s}/layout.json'))
    pairs=json.load(open(f'{w}/{s}.{rule}.pairs.json'))
    truth=json.load(open(f'{w}/connectivity/{s}_connectivity.json'))
    T=set((i,j) for i,v in enumerate(truth) for j,u in enumerate(v['unobstructed']) if u and j>i)
    obst=obstacles(L)
    for p in pairs:
        a,b=p['a'],p['b']
        if not p['navigable'] or (a,b) in T: continue
        (sa,sb),hits=meets(L,truth,obst,a,b)
        print(s, a,b, f"d={p['distance']:.2f} climb={p['climb']:.2f} storeys {sa}/{sb} floor={p['floor'] and round(p['floor'],3)} ->", ', '.join(hits) or 'NOTHING FOUND')
if __name__ == '__main__':
    main()
