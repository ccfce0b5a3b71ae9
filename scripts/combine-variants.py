#!/usr/bin/env python3
"""Online weighting of kf and the ensemble, three update rules side by side, replayed
from `pedcast forecast` records (R = 5 %, VRU and the five loo scenes): `eg`, exponentiated gradient on the mixture's squared error (what `--combine
online` does; this replay reproduces its table), and `hedge` / `hedge_abs`, Hedge on
each expert's own squared / absolute error (clipped at 4), at several learning rates.
Prints the combined ADE over kf's per scene, also for the rule started at the
filter (its weight 0.7 or 0.9 instead of 0.5), and, as the bound of any weighting by
step, the best constant weight per scene and step in hindsight. An experiment, not a
docs table.

    python3 scripts/combine-variants.py [PEDCAST_BIN]
"""
import json, math, sys, collections, os, subprocess, tempfile
def load(p):
    out={}
    for l in open(p):
        r=json.loads(l); out[(r['scene'],r['pedestrian'],r['start_frame'])]=r
    return out
def run(name, per_ped_file, method, eta, w0=0.5):
    kf=load(f'{TMP}/{name}-kf.jsonl'); en=load(f'{TMP}/{name}-ensemble.jsonl')
    res=collections.defaultdict(lambda:[0,0,0,0])
    by_scene=collections.defaultdict(list)
    for k in kf: by_scene[k[0]].append(k)
    for scene, keys in by_scene.items():
        if per_ped_file: keys.sort(key=lambda k:(k[1],k[2]))
        else: keys.sort(key=lambda k:(k[2],k[1]))
        theta=[math.log(w0/(1-w0))]*12; L=[[0.0,0.0] for _ in range(12)]; scale=[[0,0] for _ in range(12)]
        pending=[]  # (arrive_frame, file, h, weight, kfm, enm, truth)
        curfile=None
        def settle(upto, f):
            nonlocal pending
            keep=[]
            for p in sorted(pending):
                if upto is None or p[0]<=upto:
                    _,_,h,w,a,b,y=p
                    if method=='eg':
                        mix=[w*a[0]+(1-w)*b[0], w*a[1]+(1-w)*b[1]]
                        d=[a[0]-b[0],a[1]-b[1]]
                        g=2*((mix[0]-y[0])*d[0]+(mix[1]-y[1])*d[1])
                        scale[h][0]+=d[0]**2+d[1]**2; scale[h][1]+=1
                        nrm=scale[h][0]/scale[h][1]
                        if nrm>0: theta[h]=max(-30,min(30,theta[h]-eta*g/nrm))
                    else:
                        la=(a[0]-y[0])**2+(a[1]-y[1])**2; lb=(b[0]-y[0])**2+(b[1]-y[1])**2
                        if method=='hedge_abs': la,lb=math.sqrt(la),math.sqrt(lb)
                        la=min(la,4.0); lb=min(lb,4.0)
                        theta[h]=max(-30,min(30,theta[h]-eta*(la-lb)))
                else: keep.append(p)
            pending=keep
        for k in keys:
            f = k[1] if per_ped_file else scene
            if f!=curfile: settle(None,None); curfile=f
            frame=k[2]+70
            settle(frame,f)
            a=kf[k]; b=en[k]
            for h in range(12):
                w=1/(1+math.exp(-theta[h]))
                y=a['truth'][h]; ma=a['mean'][h]; mb=b['mean'][h]
                m=[w*ma[0]+(1-w)*mb[0], w*ma[1]+(1-w)*mb[1]]
                r=res[scene]
                r[0]+=math.dist(m,y); r[1]+=math.dist(ma,y); r[2]+=math.dist(mb,y); r[3]+=1
                pending.append((frame+(h+1)*10,f,h,w,ma,mb,y))
    return {s:(r[0]/r[1], r[2]/r[1]) for s,r in res.items()}
TMP = tempfile.mkdtemp()
SCENES = [('vru',True),('eth',False),('hotel',False),('univ',False),('zara1',False),('zara2',False)]
BIN = sys.argv[1] if len(sys.argv) > 1 else os.path.expanduser('~/.cache/pedcast-target/release/pedcast')
for m in ['ensemble', 'kf']:
    for name, extra in [('vru', ['--source', 'vru', '--scene', 'all'])] + [(s, ['--scene', s]) for s in ['eth', 'hotel', 'univ', 'zara1', 'zara2']]:
        with open(f'{TMP}/{name}-{m}.jsonl', 'w') as out:
            subprocess.run([BIN, 'forecast', '--model', m, '--r-level', '5', *extra], stdout=out, stderr=subprocess.DEVNULL, check=True)
for method, etas in [('eg',[0.1]),('hedge',[0.1,0.3,1,3]),('hedge_abs',[0.1,0.3,1,3])]:
    for eta in etas:
        out=[]
        for name,ppf in SCENES:
            for s,(c,e) in sorted(run(name,ppf,method,eta).items()):
                out.append(f"{s} {c:.3f}")
        print(method, eta, ' | '.join(out))
# Starting from the filter (its weight w0 at every step) instead of even weights.
for w0 in [0.7, 0.9]:
    out=[]
    for name,ppf in SCENES:
        for s,(c,e) in sorted(run(name,ppf,'eg',0.1,w0).items()):
            out.append(f"{s} {c:.3f}")
    print('eg 0.1 from kf weight', w0, ' | '.join(out))
def oracle(name):
    """The best constant weight per scene and step in hindsight: no weighting of the two
    experts' means by step reaches below it."""
    kf=load(f'{TMP}/{name}-kf.jsonl'); en=load(f'{TMP}/{name}-ensemble.jsonl')
    by=collections.defaultdict(list)
    for k in kf: by[k[0]].append(k)
    res={}
    for scene, keys in by.items():
        tot=0.0; base=0.0
        for h in range(12):
            best=min(sum(math.dist([w*kf[k]['mean'][h][0]+(1-w)*en[k]['mean'][h][0], w*kf[k]['mean'][h][1]+(1-w)*en[k]['mean'][h][1]], kf[k]['truth'][h]) for k in keys) for w in [i/20 for i in range(21)])
            tot+=best; base+=sum(math.dist(kf[k]['mean'][h], kf[k]['truth'][h]) for k in keys)
        res[scene]=tot/base
    return res
best={name: oracle(name) for name,_ in SCENES}
print('best constant weight per scene and step (hindsight):', ' | '.join(f"{s} {r:.3f}" for name,_ in SCENES for s,r in sorted(best[name].items())))
loo=[r for name,_ in SCENES if name!='vru' for r in best[name].values()]
print(f"loo mean, best constant weight in hindsight: {sum(loo)/len(loo):.3f}")
print('ensemble alone:', ' | '.join(f"{s} {e:.3f}" for name,ppf in SCENES for s,(c,e) in sorted(run(name,ppf,'eg',0.0).items())))
